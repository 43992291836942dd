"""The ``gs`` command line: :mod:`~groundstation.cli.main` and one module per subcommand."""
