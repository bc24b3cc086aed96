"""The process shells of the attention loop, installed as ``stare.services``.

One module per service process (``python -m stare.services.NAME``): annotations, ingest,
tracker, attention, eptz, detector, simdetector, parser, recorder, viewer, and the router;
each module's docstring lists the keys it reads and writes. A shell parses its config,
opens the session (`stare.services.runtime.shell`), calls the library (mostly `stare.loop`)
and publishes what it returns.

Beside them, in packages: `runtime` (config, sessions, the service loop, access control),
`launcher` (``stare run``: a router and one process per node, supervised, and the run's
report) and `mcap_io` (writing, walking and reading the recorder's MCAP files). And as
modules: `pipeline` (pipeline files) and `pipeline_edits`, `replay`, `view_offline`, and
`evaluation` (``stare eval --via-zenoh``: the in-process evaluation run through these
processes).

May import: the library and `stare.schemas`, zenoh, rerun and mcap; only `stare.cli`
imports this package.
"""
