"""Subcommands of ``acr``; each module has ``register(subparsers)``."""
