"""The simulated world: a PX4-like quadcopter over MAVLink and an emulated Qualisys stream.

Independent of ``controllers``, ``links`` and ``groundstation`` on purpose
(``docs/architecture.md``): it is the independent check of the station's model and
conventions. With ``--vehicle crazyflie`` the same plant is a Crazyflie over CRTP/UDP
instead of MAVLink: :mod:`sitl.crazyflie`, which has its own lockstep contract (CRTP
carries no timestamps); the one below is the MAVLink vehicle's.

Modules: :mod:`sitl.dynamics` (the plant; the ground station uses it in-process), with
:mod:`sitl.plant_interface` (the values and the protocol a plant shares with its callers),
:mod:`sitl.mocap_sensor` (the mocap's latency and noise) and :mod:`sitl.lag_runs` (held
commands integrated in closed form), :mod:`sitl.profiles`, :mod:`sitl.rotorpy_plant`
(rotorpy's Crazyflie as the plant, with the optional extra), :mod:`sitl.plant_response`
(step and frequency responses of a plant), :mod:`sitl.px4_modes` (arming, modes, failsafes),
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
   HEARTBEAT once a wall-clock second so it can be discovered, and one at once when
   its arming or mode changes (nothing else tells it while frozen); ``--mavlink-latency``
   applies only once the clock runs (frozen time delays nothing). A
   ``MAV_CMD_SET_MESSAGE_INTERVAL`` answered then (the station turns off the streams
   it does not read) holds from the first message of simulation time on.
2. Mocap frame ``i`` is due at simulation time ``t_i = round(i * 1e6 / rate_hz)`` µs.
   When a streaming client takes it, it is published with QTM timestamp ``t_i`` (µs)
   and frame number ``i``. A frame that *waits* (rule 3) stops the simulation at
   ``t_i``; the others are published and the simulation goes on at once.
3. Which frames wait: every published frame by default. With
   ``--lockstep-control-hz HZ`` (the station's control rate) only these do: the first
   frame published after streaming (re)starts, at ``t_0``, and then the first published
   frame at or after each control instant ``c_k = t_0 + round(k * 1e6 / HZ)`` µs that no
   earlier waiting frame covered (:func:`sitl.clock.instants_through`): after a wait at
   ``t_i`` the next wait is at the first frame at or after the first instant later than
   ``t_i``. So a rate that does not divide the mocap rate waits at the frame that
   follows each instant (30 Hz at 100 Hz mocap from frame 0: frames 0, 4, 7, 10, ...),
   and several instants inside a gap in the frames get one wait, not a burst. A station
   ticks on the same frames: its first frame and the instants counted from it. The
   frames between waits go out in order on the same socket with their own timestamps,
   held and written at once with the waiting frame that ends them (one TCP write per
   control period; the MAVLink the vehicle sent up to that frame's time is on the wire
   before it); the link is not read between waits, so what the station sends meanwhile
   is read, in order, at the next wait. The READY line says ``clock=lockstep:HZ``
   (``clock=lockstep`` without).
4. A waiting frame moves on only after a ``SET_ATTITUDE_TARGET`` (for system 0 or ours,
   any mode) arrives with ``time_boot_ms >= t_i // 1000`` -- the station echoes the
   frame's time -- or after ``--lockstep-timeout`` seconds of wall clock (default 0.5)
   for each frame published since the previous wait, this one included (the station
   has as long for the frames of a control period as when each of them waited), but
   no longer than 1 s unless ``--lockstep-timeout`` is longer (counted in
   ``stats.lockstep_timeouts``; frames that did not wait are counted in
   ``stats.frames_streamed``). After a timeout the vehicle keeps applying its last
   target, like a real vehicle, and with ``--lockstep-control-hz`` every following
   frame waits too (and times out, unanswered) until one is answered: a station that
   is slow, not lost, falls behind by one frame per timeout, as with every frame
   waiting, never by a control period (it catches up at its next control frame). The
   setpoint takes effect at ``t_i`` (plus ``--mavlink-latency`` of simulation time, if
   set). An answer to a frame that did not wait releases nothing; it is handled when
   it is read.
5. Frames a dropout suppresses, or that no client's ``frequency:N`` takes, are not
   published, never wait and are no control frame. Frame numbers count every frame,
   published or not.
6. While no client streams after streaming has started, the simulation runs in real
   time (1x), so failsafes still act; it returns to lockstep when a client streams,
   and that client's first frame waits (rule 3). With a control rate the end of a
   stream is noticed at the next wait.
7. Everything else runs on simulation time: telemetry rates, HEARTBEAT, offboard-loss
   and land timers; outgoing ``time_boot_ms`` is simulation time in ms.
8. With the same seed and a peer that only answers the waiting frames (and sends
   nothing else but between a frame and its answer), two runs are identical bit for
   bit; with ``--lockstep-control-hz`` the plant's trajectory is also the one of a peer
   that answers every frame with its last setpoint. MAVLink loss draws are seeded but
   depend on the peer's traffic.

A fleet (``--vehicles N``, :mod:`sitl.fleet`) keeps this contract with one clock for all
vehicles and these changes:

9. Frame ``i`` carries every vehicle's body (an untracked one, inside its own vehicle's
   dropout, as NaN); only when every body is inside a dropout is no frame published.
10. The world moves on past frame ``i`` once every vehicle *waited for* has its answer
    (rule 4, on that vehicle's own endpoint and for its system id or 0), or after the
    timeout (counted once per frame). A vehicle is waited for in frame ``i`` when its body
    is tracked in it and some MAVLink frame has ever arrived on its endpoint: vehicles no
    station has talked to do not hold the others back (when none is waited for, the
    frames run on unanswered, the sockets read once per frame). Every frame waits: a
    fleet refuses ``--lockstep-control-hz`` (its vehicles' waits are not sparse yet).
11. Rule 8 holds for the whole fleet; vehicle ``k`` draws from ``seed + k - 1``.
"""
