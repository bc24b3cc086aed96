"""``python -m stare``: the same as the ``stare`` command."""

import sys

from stare.cli.main import main

sys.exit(main())
