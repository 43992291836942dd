"""Write docs/tui.svg: the operator's screen during a real-time SITL flight of Ref. 3.

    python scripts/tui_screenshot.py [--out docs/tui.svg] [--seconds 12]

Starts ``gs run --sitl --manual`` (real time) with a control socket, attaches the TUI
in Textual's headless test mode, arms, takes off and starts tracking by key presses,
waits ``--seconds`` of tracking, saves the screenshot, then lands and waits for the
runtime to end.
"""

from __future__ import annotations

import argparse
import asyncio
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from groundstation.tui.app import GroundStationApp

ROOT = Path(__file__).resolve().parents[1]


async def shoot(socket: Path, out: Path, seconds: float) -> None:
    app = GroundStationApp(attach=socket)
    async with app.run_test(size=(120, 40)) as pilot:

        async def until(condition, limit: float = 60.0) -> None:
            deadline = time.monotonic() + limit
            while not condition():
                if time.monotonic() > deadline:
                    raise TimeoutError("the flight did not get there")
                await pilot.pause(0.1)

        await until(lambda: app.connected and app.phase == "idle")
        for key, phase in (("a", "armed"), ("t", "hover"), ("r", "tracking")):
            await pilot.press(key)
            if key in "at":
                await pilot.press("y")  # confirm
            await until(lambda phase=phase: app.phase == phase)
        await pilot.pause(seconds)
        app.save_screenshot(filename=out.name, path=str(out.parent))
        await pilot.press("l")
        await until(lambda: app.phase == "landed", 60.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "tui.svg")
    parser.add_argument("--seconds", type=float, default=12.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="gs-shot-", dir="/tmp") as tmp:
        socket = Path(tmp) / "control.sock"
        runtime = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "groundstation",
                "run",
                "--sitl",
                "--manual",
                "--quiet",
                "--ref",
                "ref3",
                "--log-dir",
                str(Path(tmp) / "flights"),
                "--control-socket",
                str(socket),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            deadline = time.monotonic() + 30.0
            while not socket.exists() and time.monotonic() < deadline:
                time.sleep(0.1)  # waiting for the runtime to serve its socket
            asyncio.run(shoot(socket, args.out, args.seconds))
            runtime.wait(timeout=60.0)
        finally:
            if runtime.poll() is None:
                runtime.terminate()
                runtime.wait(timeout=30.0)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
