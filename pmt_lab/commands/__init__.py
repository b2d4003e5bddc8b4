"""CLI sub-commands, one module per area.

Each module exposes ``register(subparsers)``, which adds its sub-parser(s) and sets
``handler`` on them: a callable taking the parsed namespace and returning an exit code.
Command modules may print; nothing below them may.
"""
