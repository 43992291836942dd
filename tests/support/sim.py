"""A SITL in this process (a :class:`sitl.simulation.Simulation` in a thread), on free
loopback ports: for the tests that need the vehicle's internals or no process start."""

from __future__ import annotations

import dataclasses
import threading

from sitl.config import MocapConfig, SitlConfig, VehicleConfig
from sitl.simulation import Simulation
from tests.support.waits import WAIT_S


def free_config(**changes) -> SitlConfig:
    """A config on free loopback ports (mavlink and mocap port 0)."""
    mocap = changes.pop("mocap", MocapConfig(port=0))
    vehicle = changes.pop("vehicle", VehicleConfig())
    return dataclasses.replace(
        SitlConfig(mavlink=("udp:127.0.0.1:0",), mocap=mocap, vehicle=vehicle), **changes
    )


class SimulationThread:
    """A simulation (anything with ``run``, ``stop``, ``close`` and a ``mocap`` server)
    running in a thread; stopped and joined by :meth:`close`, which re-raises what the
    thread raised."""

    def __init__(self, sim, name: str) -> None:
        self.sim = sim
        self.name = name
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.sim.run()
        except BaseException as exc:  # surfaced by close()
            self.error = exc

    @property
    def mocap_port(self) -> int:
        return self.sim.mocap.address[1]

    def close(self) -> None:
        self.sim.stop()
        self.thread.join(timeout=WAIT_S)
        assert not self.thread.is_alive(), f"SITL thread {self.name!r} did not stop"
        self.sim.close()
        if self.error is not None:
            raise self.error


class RunningSim(SimulationThread):
    """A :class:`Simulation` running in a thread; stopped and joined by :meth:`close`."""

    def __init__(self, config: SitlConfig, record_trajectory: bool = False) -> None:
        super().__init__(Simulation(config, record_trajectory=record_trajectory), "sitl")

    @property
    def mavlink_port(self) -> int:
        return int(self.sim.link.bound_uris()[0].rsplit(":", 1)[1])
