"""The simulated Crazyflie: the SITL's plant behind a CRTP-over-UDP endpoint.

``python -m sitl --vehicle crazyflie --crtp-port N`` serves one Crazyflie 2.1 (brushed,
firmware 2026.08, CRTP protocol version 12) on ``udp://127.0.0.1:N`` in the UDP format
of cflib >= 0.1.32 (``cflib/crtp/udpdriver.py``: one datagram = one CRTP packet = one
header byte + at most 30 data bytes, no checksum). The unmodified cflib connects to it
with ``SyncCrazyflie("udp://127.0.0.1:N")``. The Qualisys stream is the same as for the
PX4 vehicle (:mod:`sitl.qtm_server`). Written from the protocol, not from cflib: this
package imports neither cflib nor ``controllers``, ``links`` or ``groundstation``.

Frames: the Crazyflie's world and body frames are x forward, y left, z up
(``docs/functional-areas/lighthouse/terminology_definitions.md`` of
bitcraze/crazyflie-firmware); the plant is NED/FRD (:mod:`sitl.dynamics`), and
:mod:`sitl.crazyflie.frames` converts, in one place.

Lockstep contract (``--vehicle crazyflie --lockstep``; the station's cflib link is
written against this)
---------------------------------------------------------------------------------------
CRTP carries no timestamps, so a frame is answered by *order*, not by an echoed time.

1. Simulation time starts at 0 and stays there until the first QTM client sends
   ``streamframes``. Meanwhile the Crazyflie answers every CRTP request at t = 0, so
   cflib can connect (link, platform, log and parameter TOCs, parameter values, log
   block control); started log blocks send nothing while time stands still.
   ``--link-latency`` applies only once the clock runs (frozen time delays nothing).
2. Mocap frame ``i`` is due at simulation time ``t_i = round(i * 1e6 / rate_hz)`` µs.
   When a streaming client takes it, it is published with QTM timestamp ``t_i`` (µs)
   and frame number ``i``, and the simulation stops at ``t_i``.
3. Every published frame waits: ``--lockstep-control-hz`` (the MAVLink vehicle's
   sparse waits, :mod:`sitl`) is refused for the Crazyflie, since the link is read
   only while a frame waits and the external poses a station sends with the frames
   between would reach the on-board estimator late. A frame moves on to the next
   after the first *setpoint packet* the endpoint reads after frame ``i`` was
   published, or after ``--lockstep-timeout`` seconds of wall clock (default 0.5;
   counted in ``stats.lockstep_timeouts``). Setpoint packets are
   the commander ports: 3:0 (legacy roll/pitch/yaw/thrust, cflib ``send_setpoint``),
   7:0 (generic setpoints, any type, ``send_stop_setpoint`` included), 7:1
   (``send_notify_setpoint_stop``) and 8:0 (high-level commander: take-off, land,
   stop, go-to). A packet that is lost (``--link-loss``, a blackout) or of the wrong
   size does not release. Everything read up to and including the releasing packet is handled
   at ``t_i`` (plus ``--link-latency`` of simulation time, if set), in arrival order.
4. So a station answers frame ``i`` with any other packets first (an external pose
   ``send_extpose``, a parameter write) and exactly one setpoint packet *last*. Two
   setpoint packets for one frame release the next frame early and break
   determinism. A flight that only uses the high-level commander answers each frame
   with ``send_notify_setpoint_stop()``: it only hands the priority back to the
   high-level commander, which keeps flying (firmware ``commanderRelaxPriority``).
   After a timeout the vehicle keeps its last setpoint, and the commander watchdog
   (0.5 s level-out, 2 s motors off and locked) runs on simulation time, as on the
   real vehicle.
5. Frames a dropout suppresses, or that no client's ``frequency:N`` takes, are not
   waited for. Frame numbers count every frame, published or not.
6. While no client streams after streaming has started, the simulation runs in real
   time (1x), so the watchdog still acts; it returns to lockstep when a client streams.
7. Everything else runs on simulation time: log block periods, the log timestamps
   (ms since boot), the watchdog, the supervisor's timers, high-level trajectories.
   cflib's own traffic (link pings 15:0 every 0.1 s of wall clock, parameter and log
   control) is answered whenever it arrives and never releases a frame.
8. With the same seed and a peer that only answers frames, two runs are identical bit
   for bit. Loss draws are seeded but depend on the peer's traffic (cflib's pings).

Modules, one concept each: :mod:`~sitl.crazyflie.crtp` (the packet codec),
:mod:`~sitl.crazyflie.toc` (typed variables, TOC v2 and its CRC),
:mod:`~sitl.crazyflie.log_variables` and :mod:`~sitl.crazyflie.log_blocks` (the log
service), :mod:`~sitl.crazyflie.params` (the parameter service),
:mod:`~sitl.crazyflie.setpoints` (commander packets decoded),
:mod:`~sitl.crazyflie.commander` (priorities, thrust lock),
:mod:`~sitl.crazyflie.supervisor` (arming, watchdog, emergency stop, locked),
:mod:`~sitl.crazyflie.high_level` (take-off, land, go-to),
:mod:`~sitl.crazyflie.position_control`, :mod:`~sitl.crazyflie.thrust_model` (16-bit
command to force, the constants in one place), :mod:`~sitl.crazyflie.frames`,
:mod:`~sitl.crazyflie.firmware` (the on-board loop and estimate),
:mod:`~sitl.crazyflie.services` (each request to its replies),
:mod:`~sitl.crazyflie.endpoint` (the UDP socket, the fault knobs, the counters) and
:mod:`~sitl.crazyflie.simulation` (on the shared event loop of :mod:`sitl.simulation`).
"""
