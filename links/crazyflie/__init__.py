"""The Crazyflie backend of the vehicle link, on cflib (>= 0.1.32).

:mod:`~links.crazyflie.link` (:class:`~links.crazyflie.link.CrazyflieLink`, the
``[link].backend = "crazyflie"`` link), :mod:`~links.crazyflie.setpoint` (our
``(T, roll, pitch, yaw)`` as the legacy attitude setpoint, and its sign chain),
:mod:`~links.crazyflie.thrust` (thrust command to force: the vehicle profiles),
:mod:`~links.crazyflie.telemetry` (log blocks to :class:`links.vehicle.Telemetry`),
:mod:`~links.crazyflie.supervisor_port` (the supervisor's requests and answers),
:mod:`~links.crazyflie.vehicle_setup` (parameters and log blocks set up on the vehicle),
:mod:`~links.crazyflie.cflib_driver` (cflib's import, URIs and TOC cache) and
:mod:`~links.crazyflie.deadline` (waits bounded on two clocks). cflib is imported only
when a link connects (:func:`~links.crazyflie.cflib_driver.load_cflib`), so the rest
works without it.
"""
