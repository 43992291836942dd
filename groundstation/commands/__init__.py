"""The ``gs`` subcommands, one module each; each module has ``register(subparsers)``.

A module's ``register`` adds its parser with a one-line ``help`` (what ``gs --help``
lists) and sets ``handler`` to a function ``(args) -> exit code``.
"""

from groundstation.commands import config, constraints, eval, report, run, sitl, tui

COMMANDS = (run, report, config, constraints, eval, sitl, tui)
