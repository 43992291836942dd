"""The station's fleet: one MPC per vehicle in one process, kept apart, one e-stop.

- :mod:`~groundstation.fleet.session`: :func:`open_fleet`, every vehicle's session (link,
  pose source, estimator, controller, supervisor, recorder) on one clock, and the fleet
  SITL when asked.
- :mod:`~groundstation.fleet.pacing`: one schedule for every session, lockstep or real time.
- :mod:`~groundstation.fleet.runtime`: the loop: every session ticked in turn on one
  thread; a failed session is contained.
- :mod:`~groundstation.fleet.supervisor`: the fleet's rules above the vehicles' own: the
  e-stop, a vehicle's failsafe, the separation of estimates and of the MPCs' plans
  (reference time-shifting); :mod:`~groundstation.fleet.separation` their geometry.
- :mod:`~groundstation.fleet.scripts`: each vehicle's headless script, starts staggered.
- :mod:`~groundstation.fleet.log` and :mod:`~groundstation.fleet.report`: one directory
  per fleet flight (a flight log per vehicle, the fleet's events) and its report.

The configuration is a fleet file (:mod:`groundstation.config.fleet_file`).
"""
