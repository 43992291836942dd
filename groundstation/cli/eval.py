"""``gs eval``: fly a reference with a controller against the in-process plant (paper §IV-C)."""

from __future__ import annotations

import argparse
import json
import sys

from controllers.constraint_sets import SET_NAMES
from controllers.qp import BACKENDS
from groundstation.controller_factory import CONTROLLER_NAMES
from groundstation.errors import UsageError
from sitl.dynamics import PROFILES


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``gs eval`` to the subcommands."""
    parser = sub.add_parser(
        "eval",
        help="run a reference with FB-MPC, PWA-MPC or the geometric baseline against the "
        "simulated plant (in-process)",
        description=(
            "Closed loop in-process: the reference (ref1..ref4, an aggressive one such as "
            "fig8-fast, or a way-point .csv/.toml file), the controller with its Table III "
            "preset (Ref. 1's for the others), the plant of the SITL. Prints "
            "RMS tracking error per axis and in total, the maximum error, the share of "
            "steps with u on the boundary of U, the controller step time and fallbacks. "
            "The controller is built as in a flight and, off the ideal profile, given the "
            "flight's state estimate from the plant's mocap poses."
        ),
    )
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--ref",
        metavar="REF",
        help="ref1..ref4, fig8-slow, fig8-medium, fig8-fast, circle-fast, zigzag, bounce, or a "
        "way-point file",
    )
    what.add_argument(
        "--all",
        action="store_true",
        help="the paper's matrix: Ref. 1-4 x FB-MPC (with the paper's S_v), PWA-MPC, and "
        "FB-MPC with B_v on Ref. 4",
    )
    what.add_argument(
        "--suite",
        choices=("paper", "aggressive"),
        help="every reference of a suite with the chosen controller, set and plant: paper "
        "(Ref. 1-4) or aggressive (figure-eights at 50/75/95 %% of the tilt limit, a fast "
        "circle, a zigzag, a vertical bounce)",
    )
    parser.add_argument(
        "--controller",
        choices=CONTROLLER_NAMES,
        default="fbmpc",
        help="fbmpc (default), pwampc (the paper's baseline) or geometric (a cascaded "
        "Mellinger/Lee position PID with the Crazyflie firmware's gains, at 50 Hz)",
    )
    parser.add_argument(
        "--set",
        dest="constraint_set",
        choices=SET_NAMES,
        default="yaw",
        help="FB-MPC's flat input constraint set (default: yaw, the yaw-frame set, the "
        "best sound one; sv is the paper's S_v)",
    )
    parser.add_argument(
        "--lag-s",
        type=float,
        default=0.0,
        metavar="S",
        help="lag-aware FB-MPC: first-order time constant (s) from commanded to achieved "
        "horizontal acceleration (default 0: the paper's model)",
    )
    parser.add_argument(
        "--lag-z-s",
        type=float,
        default=None,
        metavar="S",
        help="the same for the vertical axis (default: --lag-s)",
    )
    parser.add_argument(
        "--drag-per-s",
        type=float,
        default=0.0,
        metavar="K",
        help="with --lag-s: the model's linear drag (1/s), e.g. 0.24 for a Crazyflie",
    )
    parser.add_argument(
        "--rate-hz",
        type=float,
        default=None,
        metavar="HZ",
        help="fly the preset's Q, R at this rate (default: the preset's 1/ts)",
    )
    parser.add_argument(
        "--horizon-s",
        type=float,
        default=None,
        metavar="S",
        help="preview time Np ts (s): Np = round(S / ts) (default: the preset's Np)",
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
    # the evaluation is imported by the command, not by every gs command's parser
    from groundstation.evaluation.closed_loop import (
        EvaluationError,
        RunResult,
        RunSpec,
        run_closed_loop,
    )
    from groundstation.evaluation.matrix import format_table, paper_matrix, suite_matrix

    state = "auto" if args.state is None else args.state
    lag_z = args.lag_s if args.lag_z_s is None else args.lag_z_s
    try:
        if args.all:
            specs = paper_matrix(
                args.profile, args.backend, args.seed, args.duration, state, args.offset_free
            )
        else:
            fields = {
                "controller": args.controller,
                "constraint_set": args.constraint_set,
                "profile": args.profile,
                "backend": args.backend,
                "seed": args.seed,
                "duration_s": args.duration,
                "state_source": state,
                "offset_free": args.offset_free,
                "lag_s": (args.lag_s, args.lag_s, lag_z),
                "drag_per_s": args.drag_per_s,
                "rate_hz": args.rate_hz,
                "horizon_s": args.horizon_s,
            }
            if args.suite:
                specs = suite_matrix(args.suite, **fields)
            else:
                specs = (RunSpec(reference=args.ref, **fields),)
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
