"""One module per ``silo-uq`` command: ``add(subparsers)`` registers it."""
