"""The Crazyflie backend of the vehicle link, on cflib (>= 0.1.32).

:mod:`~links.crazyflie.link` (:class:`~links.crazyflie.link.CrazyflieLink`, the
``[link].backend = "crazyflie"`` link), :mod:`~links.crazyflie.setpoint` (our
``(T, roll, pitch, yaw)`` as the legacy attitude setpoint, and its sign chain),
:mod:`~links.crazyflie.thrust` (thrust command to force: the vehicle profiles) and
:mod:`~links.crazyflie.telemetry` (log blocks to :class:`links.vehicle.Telemetry`).
cflib is imported only when a link connects, so the rest works without it.
"""
