"""The ``stare`` command: `main` dispatches to one module per subcommand.

May import: everything, including `stare.services`; nothing imports it.
"""
