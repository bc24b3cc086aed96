"""``python -m stare``: the same as the ``stare`` command."""

import sys

from .cli import main

sys.exit(main())
