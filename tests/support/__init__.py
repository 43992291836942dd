"""What the tests share, one concept per module (the suite's ``tests/problems.py``).

- :mod:`tests.support.waits`: :data:`~tests.support.waits.WAIT_S` and the one bounded
  wait on a condition, :func:`~tests.support.waits.wait_until` (and its async twin);
- :mod:`tests.support.ports`: loopback ports that are free, or that nobody listens on;
- :mod:`tests.support.processes`: the SITL and ``gs`` commands as child processes,
  through the station's own :class:`groundstation.child_process.ChildProcess`;
- :mod:`tests.support.sim`: a SITL in this process, on free ports;
- :mod:`tests.support.lockstep`: the input box the link tests fly in, and a lockstep
  flight driver;
- :mod:`tests.support.fixtures`: ``sitl`` and ``closing`` (a plugin, for every test);
- :mod:`tests.support.audit`: the suite-wide boundary and bind audits (a plugin).
"""
