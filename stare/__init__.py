"""stare: SCFG activity parsing and information-theoretic ePTZ attention.

The library, one subpackage per subject, each layer importing only those below it:

- `stare.cli`: the ``stare`` command (the only layer that reaches everything);
- `stare.services`: the Zenoh process shells (the ``services/`` folder);
- `stare.evaluation`: policies scored on annotations, recordings and pixels;
- `stare.loop`: the attention loop's handlers, messages in and out (`stare.schemas`,
  the ``schemas/`` folder, is the wire contract it builds on);
- `stare.belief`, `stare.attention`, `stare.synth`; `stare.parsing`, `stare.vision`;
  `stare.grammar`, `stare.virat`: the core, which knows nothing of messages or I/O.

``pyproject.toml``'s import-linter contracts state the rule (tests/test_layers.py).
"""
