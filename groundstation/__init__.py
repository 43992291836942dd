"""The application: the ``gs`` command line and everything a flight needs.

Sub-packages, one concept each (``docs/architecture.md`` draws the data flow):

- :mod:`groundstation.cli`: the command line, one module per subcommand.
- :mod:`groundstation.flight`: one flight: the vehicle session (link, pose, estimator,
  controller, supervisor, recorder), its control loop and pacing, the supervisor, the
  supervisor's actions, the flight scripts and segments.
- :mod:`groundstation.estimation`: the state estimator fed by mocap poses.
- :mod:`groundstation.operator`: the operator protocol: typed messages, the control
  socket's server and its client.
- :mod:`groundstation.logs`: flight logs: the recorder that writes them, the reader,
  the report, and the one place tracking metrics are computed.
- :mod:`groundstation.evaluation`: in-process closed-loop evaluation (``gs eval``).
- :mod:`groundstation.figures`: the paper's figures, drawn with matplotlib.
- :mod:`groundstation.tui`: the operator's terminal UI, its panels and plots.
- :mod:`groundstation.config`: the configuration: its schema (each section the dataclass
  its component consumes), the loader and the commented default file.

Top-level modules: :mod:`~groundstation.settings` (a setting's unit, meaning, source
and check, for every configuration field), :mod:`~groundstation.controller_factory`,
:mod:`~groundstation.set_cache`, :mod:`~groundstation.errors`.
"""
