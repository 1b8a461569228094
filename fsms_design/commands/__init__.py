"""One module per ``fsms-design`` subcommand; each has ``register(subparsers)``."""
