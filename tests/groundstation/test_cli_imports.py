"""What the ``gs`` entry point imports before a subcommand runs.

Every station child a flight starts (``gs run``) pays the import of every subcommand's
parser: the heavy parts of a command are imported when it runs, not when it registers.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from groundstation.cli.main import COMMANDS, main

HEAVY = ("scipy.optimize", "scipy.spatial", "matplotlib", "textual", "dask")
"""Third-party packages no subcommand's parser needs (0.1-0.6 s of import each)."""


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


def test_the_gs_entry_point_imports_no_heavy_third_party_package():
    """``gs run``'s path to its handler: the entry point and every parser, built."""
    code = (
        "import sys; import groundstation.cli.main as m; m.build_parser(); "
        f"print(sorted(n for n in sys.modules if n.startswith({HEAVY!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.parametrize("command", [m.__name__.rsplit(".", 1)[1] for m in COMMANDS])
def test_every_subcommand_still_has_its_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: gs {command} ")


def test_gs_sitl_hands_its_options_to_the_sitls_parser(capsys):
    """Parsed by the SITL's own parser when the command runs: its choices still hold."""
    with pytest.raises(SystemExit) as exit_:
        main(["sitl", "--profile", "no-such-profile"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: gs sitl ") and "'no-such-profile'" in err


def test_gs_runs_flight_stack_and_the_papers_references_import_no_scipy():
    """A gs run child imports its handler and builds its reference (ref1's minimum-snap
    spline among them): none of it needs scipy, whose import is 0.4-0.7 s of CPU."""
    code = (
        "import sys; import groundstation.cli.run_command, groundstation.cli.run_flight; "
        "from controllers.references import get_reference; "
        "[get_reference(f'ref{i}').sample([0.0, 1.0]) for i in range(1, 5)]; "
        "print(sorted(n for n in sys.modules if n.split('.')[0] in ('scipy', 'osqp')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
