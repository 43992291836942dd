"""What the ``gs`` entry point imports before a subcommand runs.

Every station child a flight starts (``gs run``) pays the import of every subcommand's
parser: the heavy parts of a command are imported when it runs, not when it registers.
"""

from __future__ import annotations

import subprocess
import sys


def test_the_gs_parser_does_not_import_dask_or_the_sweep_statistics():
    code = (
        "import sys; import groundstation.cli.main as m; m.build_parser(); "
        "print(sorted(n for n in ('dask', 'distributed', 'groundstation.sweep.engine', "
        "'groundstation.sweep.statistics') if n in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_gs_sweep_still_reaches_its_command(tmp_path):
    """The lazy handler imports the command: a missing spec is the command's own error."""
    out = subprocess.run(
        [sys.executable, "-m", "groundstation", "sweep", str(tmp_path / "none.toml")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2, out.stderr
    assert "none.toml" in out.stderr
