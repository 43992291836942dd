"""``gs eval``: fly a reference with a controller against the in-process plant (paper §IV-C)."""

from __future__ import annotations

import argparse
import json
import sys

from controllers.qp import BACKENDS
from groundstation.errors import UsageError
from groundstation.evaluation.closed_loop import (
    CONTROLLER_NAMES,
    SET_NAMES,
    EvaluationError,
    RunResult,
    RunSpec,
    format_table,
    paper_matrix,
    run_closed_loop,
)
from sitl.dynamics import PROFILES


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``gs eval`` to the subcommands."""
    parser = sub.add_parser(
        "eval",
        help="run a reference with FB-MPC or PWA-MPC against the simulated plant (in-process)",
        description=(
            "Closed loop in-process: the reference (ref1..ref4 or a way-point .csv/.toml "
            "file), the controller with its Table III preset, the plant of the SITL. Prints "
            "RMS tracking error per axis and in total, the maximum error, the share of "
            "steps with u on the boundary of U, the controller step time and fallbacks. "
            "The controller is built as in a flight and, off the ideal profile, given the "
            "flight's state estimate from the plant's mocap poses."
        ),
    )
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--ref", metavar="REF", help="ref1, ref2, ref3, ref4 or a way-point file")
    what.add_argument(
        "--all",
        action="store_true",
        help="the paper's matrix: Ref. 1-4 x FB-MPC, PWA-MPC, and FB-MPC with B_v on Ref. 4",
    )
    parser.add_argument("--controller", choices=CONTROLLER_NAMES, default="fbmpc")
    parser.add_argument(
        "--set",
        dest="constraint_set",
        choices=SET_NAMES,
        default="sv",
        help="FB-MPC's flat input constraint set (default: sv, the paper's S_v)",
    )
    parser.add_argument("--profile", choices=tuple(PROFILES), default="crazyflie")
    parser.add_argument(
        "--backend", choices=BACKENDS, default=None, help="QP backend (default: the faster, daqp)"
    )
    parser.add_argument(
        "--state",
        choices=("true", "estimator"),
        default=None,
        help="the controller's state: the plant's true one, or the runtime's estimator fed "
        "with the plant's mocap poses (default: true on ideal, estimator otherwise)",
    )
    parser.add_argument(
        "--offset-free",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="feed the estimated disturbance acceleration to the controller (default: on; "
        "the paper's MPC is without)",
    )
    parser.add_argument("--plot", metavar="DIR", help="write the paper's figures into DIR")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--seed", type=int, default=0, help="seed of the plant's noise")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="fly only the first S seconds of the reference (default: all of it)",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Fly the requested runs and print their metrics; exit code 0."""
    state = "auto" if args.state is None else args.state
    try:
        if args.all:
            specs = paper_matrix(
                args.profile, args.backend, args.seed, args.duration, state, args.offset_free
            )
        else:
            specs = (
                RunSpec(
                    reference=args.ref,
                    controller=args.controller,
                    constraint_set=args.constraint_set,
                    profile=args.profile,
                    backend=args.backend,
                    seed=args.seed,
                    duration_s=args.duration,
                    state_source=state,
                    offset_free=args.offset_free,
                ),
            )
        results: list[RunResult] = [run_closed_loop(spec) for spec in specs]
    except EvaluationError as exc:
        raise UsageError(str(exc)) from exc
    if args.json:
        json.dump([r.to_json() for r in results], sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        first = results[0]
        print(
            f"profile {args.profile}, seed {args.seed}, state {first.state_source}, "
            f"offset-free {'on' if first.offset_free else 'off'}"
        )
        print(format_table(results))
    if args.plot:
        from groundstation.figures.tracking import write_figures

        for path in write_figures(results, args.plot):
            print(f"wrote {path}", file=sys.stderr if args.json else sys.stdout)
    return 0
