"""The simulated world: a PX4-like quadcopter over MAVLink and an emulated Qualisys stream.

Independent of ``controllers``, ``links`` and ``groundstation`` on purpose
(``docs/architecture.md``): it is the independent check of the station's model and
conventions. With ``--vehicle crazyflie`` the same plant is a Crazyflie over CRTP/UDP
instead of MAVLink: :mod:`sitl.crazyflie`, which has its own lockstep contract (CRTP
carries no timestamps); the one below is the MAVLink vehicle's.

Modules: :mod:`sitl.dynamics` (the plant; the ground station uses it in-process),
:mod:`sitl.profiles`, :mod:`sitl.rotorpy_plant` (rotorpy's Crazyflie as the plant, with the
optional extra), :mod:`sitl.plant_response` (step and frequency responses of a plant),
:mod:`sitl.px4_modes` (arming, modes, failsafes),
:mod:`sitl.onboard_control`, :mod:`sitl.battery`, :mod:`sitl.telemetry`,
:mod:`sitl.mavlink_endpoint`, :mod:`sitl.qtm_server`, :mod:`sitl.clock`, :mod:`sitl.event_loop`,
:mod:`sitl.simulation` (the event loop, its vehicle-neutral core and the MAVLink
vehicle), :mod:`sitl.fleet`, :mod:`sitl.fleet_config`, :mod:`sitl.fleet_collisions` (N
MAVLink vehicles in one process, ``--vehicles N``), :mod:`sitl.config`, :mod:`sitl.cli`;
the sub-package :mod:`sitl.crazyflie`.

Lockstep contract (``--lockstep``; the ground station is written against this)
-------------------------------------------------------------------------------
1. Simulation time starts at 0 and stays there until the first QTM client sends
   ``streamframes``. Meanwhile the vehicle answers MAVLink (at t = 0) and sends a
   HEARTBEAT once a wall-clock second so it can be discovered; ``--mavlink-latency``
   applies only once the clock runs (frozen time delays nothing).
2. Mocap frame ``i`` is due at simulation time ``t_i = round(i * 1e6 / rate_hz)`` µs.
   When a streaming client takes it, it is published with QTM timestamp ``t_i`` (µs)
   and frame number ``i``, and the simulation stops at ``t_i``.
3. It moves on to the next frame only after a ``SET_ATTITUDE_TARGET`` (for system 0 or
   ours, any mode) arrives with ``time_boot_ms >= t_i // 1000`` -- the station echoes
   the frame's time -- or after ``--lockstep-timeout`` seconds of wall clock (default
   0.5; counted in ``stats.lockstep_timeouts``). After a timeout the vehicle keeps
   applying its last target, like a real vehicle. The setpoint takes effect at ``t_i``
   (plus ``--mavlink-latency`` of simulation time, if set).
4. Frames a dropout suppresses, or that no client's ``frequency:N`` takes, are not
   waited for. Frame numbers count every frame, published or not.
5. While no client streams after streaming has started, the simulation runs in real
   time (1x), so failsafes still act; it returns to lockstep when a client streams.
6. Everything else runs on simulation time: telemetry rates, HEARTBEAT, offboard-loss
   and land timers; outgoing ``time_boot_ms`` is simulation time in ms.
7. With the same seed and a peer that only answers frames, two runs are identical bit
   for bit. MAVLink loss draws are seeded but depend on the peer's traffic.

A fleet (``--vehicles N``, :mod:`sitl.fleet`) keeps this contract with one clock for all
vehicles and these changes:

8. Frame ``i`` carries every vehicle's body (an untracked one, inside its own vehicle's
   dropout, as NaN); only when every body is inside a dropout is no frame published.
9. The world moves on past frame ``i`` once every vehicle *waited for* has its answer
   (rule 3, on that vehicle's own endpoint and for its system id or 0), or after the
   timeout (counted once per frame). A vehicle is waited for in frame ``i`` when its body
   is tracked in it and some MAVLink frame has ever arrived on its endpoint: vehicles no
   station has talked to do not hold the others back (when none is waited for, the
   frames run on unanswered, the sockets read once per frame).
10. Rule 7 holds for the whole fleet; vehicle ``k`` draws from ``seed + k - 1``.
"""
