"""The ``gs`` subcommands, one module each; each module has ``register(subparsers)``.

A module's ``register`` adds its parser with a one-line ``help`` (what ``gs --help``
lists) and sets ``handler`` to a function ``(args) -> exit code``.
"""

from groundstation.commands import constraints, eval, sitl

COMMANDS = (constraints, eval, sitl)
