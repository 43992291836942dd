"""Speed of one MPC step: FB-MPC and PWA-MPC against the same QP solved bare.

For each horizon Np in (10, 20, 50) a closed-loop run of FB-MPC on the exact double
integrator, kicked every 15 steps so that the input set is active in a share of the
steps, gives a sequence of (state, time). Every method then replays the same
sequence (same QPs, in order, so hot and warm starts work as in flight):

* ``fbmpc-daqp``, ``fbmpc-osqp``: the whole ``FBMPC.step`` (reference window, QP,
  ``phi_psi``, checks, result object);
* ``fbmpc-daqp-general``, ``fbmpc-daqp-refs``: the same step without the grid's fast
  path (``_step_on_grid``: the precomputed linear term through the general
  ``_solve_precomputed`` and ``_result``), and solving from the references
  (``precompute=False``), interleaved step by step with ``fbmpc-daqp`` and ``bare-daqp``;
* ``bare-daqp``: ``daqp.Model.update(f) + solve()`` on the same condensed QP, ``f``
  computed before the clock starts (the solver alone, hot-started);
* ``bare-osqp``: ``OSQP.update(q, l, u) + solve()`` on the same sparse QP, data
  computed before the clock starts;
* ``cvxpy``: the same QP built as a cvxpy problem and solved, rebuilt every step (on
  the first :data:`CVXPY_STEPS` steps only; it is slow);
* ``pwampc-daqp``, ``pwampc-osqp``, ``pwa-bare-daqp``: the PWA-MPC step and its QP
  solved bare, on the same states;
* ``fbmpc-lag-daqp``, ``fbmpc-lag-osqp``: the lag-aware FB-MPC step (9 states: the lag
  filter's achieved acceleration joins position and velocity; the same ``Np`` inputs and
  constraints, a denser condensed Hessian), on the same states. Its ratio to
  ``fbmpc-<backend>`` is printed as ``x fbmpc``.

The input set is the hull of the apex, 10 rim points and the top of V-tilde (20 facets,
sound). Prints median and p99 in microseconds and the ratios to ``bare-daqp``; writes
``benchmarks/results/mpc_step.json``. Not part of the test suite. ``--horizons 20
--daqp-only`` times only the interleaved DAQP block at Np = 20 (a few seconds)::

    python benchmarks/mpc_step.py [--horizons 10 20 50] [--daqp-only]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.fbmpc import FBMPC
from controllers.flatness import h_psi
from controllers.interface import VehicleState
from controllers.limits import InputLimits
from controllers.polytope import Polytope
from controllers.pwampc import PWAMPC
from controllers.qp import DAQPBackend, OSQPBackend
from controllers.references.base import ReferenceSample

HORIZONS = (10, 20, 50)
STEPS = 600
CVXPY_STEPS = 25
KICK_EVERY = 15
TS = 0.1
Q, R_V, R_U = [35, 35, 50, 5, 5, 5], [1, 1, 1], [5, 75, 75]  # Table III, Ref. 1
OUT = Path(__file__).parent / "results" / "mpc_step.json"
LAG_S, DRAG = (0.177, 0.177, 0.073), 0.24  # the crazyflie profile's identified lag and drag


@dataclass(frozen=True)
class Sinusoid:
    """A smooth reference (the paper's Ref. 4 is a sinusoid too)."""

    name: str = "bench-sinusoid"
    duration_s: float = STEPS * TS

    def sample(self, t):
        t = np.asarray(t, dtype=float)[..., None]
        a, w = np.array([0.6, 0.4, 0.3]), np.array([0.5, 0.8, 0.6])
        return ReferenceSample(
            t=t[..., 0],
            position=np.array([0.0, 0.0, 1.0]) + a * np.sin(w * t),
            velocity=a * w * np.cos(w * t),
            acceleration=-a * w**2 * np.sin(w * t),
        )


def cone_cap_set(limits: InputLimits, n_rim: int = 10) -> Polytope:
    """Hull of the apex (0, 0, -g), n_rim points of the rim of V-tilde and its top."""
    g, tmax, eps = limits.g, limits.thrust_max, limits.tilt_max_rad
    angles = 2 * math.pi * np.arange(n_rim) / n_rim
    rim = np.stack(
        [
            tmax * math.sin(eps) * np.cos(angles),
            tmax * math.sin(eps) * np.sin(angles),
            np.full(n_rim, tmax * math.cos(eps) - g),
        ],
        axis=1,
    )
    return Polytope.from_vertices(np.vstack([[0, 0, -g], rim, [0, 0, tmax - g]]))


def closed_loop_states(controller: FBMPC, rng: np.random.Generator) -> list[VehicleState]:
    """States of a kicked closed loop on the exact model (the replayed sequence)."""
    xi, states = controller.window.xi[0].copy(), []
    for k in range(STEPS):
        if k % KICK_EVERY == 0:
            xi = xi + np.concatenate([rng.normal(0, 0.3, 3), rng.normal(0, 1.0, 3)])
        state = VehicleState(xi, 0.0)
        states.append(state)
        xi = controller.model.step(xi, h_psi(controller.step(state, k * TS).u, 0.0))
    return states


def timed(fn, items) -> tuple[np.ndarray, list]:
    """Call ``fn`` on each item with the GC off; wall times (s) and return values."""
    times, outs = np.empty(len(items)), []
    gc.collect()
    gc.disable()
    try:
        for i, item in enumerate(items):
            start = time.perf_counter()
            outs.append(fn(item))
            times[i] = time.perf_counter() - start
    finally:
        gc.enable()
    return times, outs


def interleaved(methods: dict[str, tuple]) -> dict[str, tuple[np.ndarray, list]]:
    """Each method ``name: (fn, items)`` called on its items in turn, item ``i`` of every
    method one after the other (GC off), so that all of them see the same machine load;
    per method the wall times (s) of its calls and their return values. The order rotates
    by one method per item: the first call after the others ran finds less of its data in
    the caches (2 to 4 us at Np = 20), so a fixed order would charge that to one method."""
    names = list(methods)
    n = len(methods[names[0]][1])
    times = {name: np.empty(n) for name in names}
    outs: dict[str, list] = {name: [] for name in names}
    gc.collect()
    gc.disable()
    try:
        for i in range(n):
            shift = i % len(names)
            for name in names[shift:] + names[:shift]:
                fn, items = methods[name]
                start = time.perf_counter()
                outs[name].append(fn(items[i]))
                times[name][i] = time.perf_counter() - start
    finally:
        gc.enable()
    return {name: (times[name], outs[name]) for name in names}


def bare_daqp_solver(backend: DAQPBackend, params: list[tuple]):
    """The condensed QP solved by a fresh hot-started daqp.Model, f precomputed: the
    solve function and its items."""
    import daqp

    c = backend.condensed
    fs = [c.M @ np.concatenate([x0, xr.ravel(), wr.ravel()]) + c.f_const for x0, xr, wr in params]
    model = daqp.Model()
    model.setup(c.H, fs[0], backend._A, backend._bupper, backend._blower)

    def solve(f):
        model.update(f=f)
        return model.solve()

    return solve, fs


def bare_daqp(backend: DAQPBackend, params: list[tuple]) -> tuple[np.ndarray, list]:
    """:func:`bare_daqp_solver` timed alone."""
    return timed(*bare_daqp_solver(backend, params))


def bare_osqp(backend: OSQPBackend, params: list[tuple]) -> tuple[np.ndarray, list]:
    """The sparse QP solved by a fresh warm-started OSQP, q, l, u precomputed."""
    import osqp

    p = backend.problem
    data = []
    for x0, xr, wr in params:
        q = -np.concatenate([(xr @ p.Q).ravel(), (wr @ p.R).ravel()])
        lo, up = backend._l0.copy(), backend._u0.copy()
        lo[: p.nx] = up[: p.nx] = p.A @ x0 + p.r
        data.append((q, lo, up))
    solver = osqp.OSQP()
    # set up from the same data as the backend (OSQP's cost scaling depends on q)
    solver.setup(
        backend._P,
        np.zeros_like(data[0][0]),
        backend._Acons,
        backend._l0,
        backend._u0,
        **backend.settings,
    )

    def solve(d):
        solver.update(q=d[0], l=d[1], u=d[2])
        return solver.solve(raise_error=False)

    return timed(solve, data)


def cvxpy_rebuilt(controller: FBMPC, params: list[tuple]) -> np.ndarray | None:
    """The FB-MPC QP built and solved by cvxpy, from scratch each step."""
    try:
        import cvxpy as cp
    except ImportError:
        return None
    p = controller.problem

    def solve(item):
        x0, xr, wr = item
        W = cp.Variable((p.horizon, 3))
        xi, cost, cons = x0, 0, []
        for i in range(p.horizon):
            xi = p.A @ xi + p.B @ W[i]
            cost += cp.quad_form(xi - xr[i], p.Q) + cp.quad_form(W[i] - wr[i], p.R)
            cons.append(p.G @ W[i] <= p.h)
        cp.Problem(cp.Minimize(cost), cons).solve()
        return W.value

    return timed(solve, params[:CVXPY_STEPS])[0]


def summary(times: np.ndarray) -> dict[str, float]:
    return {
        "median_us": float(np.median(times) * 1e6),
        "p99_us": float(np.percentile(times, 99) * 1e6),
        "n": int(times.size),
    }


def controller_row(times: np.ndarray, results: list, controller) -> dict:
    """A controller's row: its step times, mean solver iterations and fallbacks."""
    return {
        **summary(times),
        "iterations_mean": float(np.mean([r.iterations for r in results])),
        "fallbacks": controller.stats.fallbacks,
    }


def run_horizon(Np: int, limits: InputLimits, S: Polytope, daqp_only: bool = False) -> dict:
    ref = Sinusoid()
    rng = np.random.default_rng(Np)
    states = closed_loop_states(FBMPC(ref, S, Q, R_V, TS, Np), rng)
    times_s = [k * TS for k in range(STEPS)]
    items = list(zip(states, times_s, strict=True))
    rows: dict[str, dict] = {}
    # FB-MPC with DAQP, the same step solving from the references (the formulation
    # before the precomputed linear term) and the bare solve, side by side per step
    ctrl = FBMPC(ref, S, Q, R_V, TS, Np)
    general_ctrl = FBMPC(ref, S, Q, R_V, TS, Np)
    general_ctrl._fast = False  # the precomputed step through the general path
    refs_ctrl = FBMPC(ref, S, Q, R_V, TS, Np, precompute=False)
    params = []
    for state, t in items:
        xr, vr = ctrl.window.window(t)
        params.append((state.xi, np.array(xr), np.array(vr)))
    bare_fn, bare_items = bare_daqp_solver(ctrl.backend, params)
    side = interleaved(
        {
            "fbmpc-daqp": (lambda it: ctrl.step(*it), items),
            "fbmpc-daqp-general": (lambda it: general_ctrl.step(*it), items),
            "fbmpc-daqp-refs": (lambda it: refs_ctrl.step(*it), items),
            "bare-daqp": (bare_fn, bare_items),
        }
    )
    daqp_ctrl, daqp_results = ctrl, side["fbmpc-daqp"][1]
    active = [bool(np.min(S.b - r.plan @ S.A.T) < 1e-7) for r in daqp_results]
    v0_on_boundary = [bool(S.margin(r.v) < 1e-7) for r in daqp_results]
    side_ctrls = {
        "fbmpc-daqp": ctrl,
        "fbmpc-daqp-general": general_ctrl,
        "fbmpc-daqp-refs": refs_ctrl,
    }
    for name, side_ctrl in side_ctrls.items():
        rows[name] = controller_row(*side[name], side_ctrl)
    rows["bare-daqp"] = {
        **summary(side["bare-daqp"][0]),
        "iterations_mean": float(
            np.mean([info["iterations"] for *_, info in side["bare-daqp"][1]])
        ),
    }
    out = {
        "Np": Np,
        "steps": STEPS,
        "share_constraint_active_in_plan": float(np.mean(active)),
        "share_v0_on_boundary": float(np.mean(v0_on_boundary)),
        "methods": rows,
    }
    if daqp_only:
        return out
    for name in ("osqp",):
        ctrl = FBMPC(ref, S, Q, R_V, TS, Np, backend=name)
        t, results = timed(lambda it, c=ctrl: c.step(*it), items)
        rows[f"fbmpc-{name}"] = controller_row(t, results, ctrl)
        v0_gap = max(
            float(np.max(np.abs(a.v - b.v))) for a, b in zip(daqp_results, results, strict=True)
        )
    for name in ("daqp", "osqp"):  # the lag-aware step: 9 states, the same Np inputs
        lagged = FBMPC(ref, S, Q, R_V, TS, Np, backend=name, lag_s=LAG_S, drag_per_s=DRAG)
        t, results = timed(lambda it, c=lagged: c.step(*it), items)
        rows[f"fbmpc-lag-{name}"] = controller_row(t, results, lagged)
    fb_params = params
    t, _ = bare_osqp(FBMPC(ref, S, Q, R_V, TS, Np, backend="osqp").backend, fb_params)
    rows["bare-osqp"] = summary(t)
    t = cvxpy_rebuilt(daqp_ctrl, fb_params)
    if t is not None:
        rows["cvxpy-rebuilt"] = summary(t)
    for name in ("daqp", "osqp"):
        pwa = PWAMPC(ref, Q, R_U, TS, Np, backend=name)
        t, results = timed(lambda it, c=pwa: c.step(*it), items)
        rows[f"pwampc-{name}"] = controller_row(t, results, pwa)
        if name == "daqp":
            pwa_daqp = pwa
    # the PWA QPs of the replay, each solved bare by the hot-started model of its point
    pwa_params = []
    for state, t in items:
        xr, _ = pwa_daqp.window.window(t)
        k = pwa_daqp.window.index(t)
        pwa_params.append(
            (pwa_daqp.nearest_point(state.xi), state.xi, np.array(xr), pwa_daqp._u_grid[k : k + Np])
        )
    models = {}
    import daqp

    fs = []
    for j, x0, xr, ur in pwa_params:
        b = pwa_daqp.backends[j]
        c = b.condensed
        fs.append((j, c.M @ np.concatenate([x0, xr.ravel(), ur.ravel()]) + c.f_const))
        if j not in models:
            models[j] = daqp.Model()
            models[j].setup(c.H, fs[-1][1], b._A, b._bupper, b._blower)

    def solve(item):
        models[item[0]].update(f=item[1])
        return models[item[0]].solve()

    t, _ = timed(solve, fs)
    rows["pwa-bare-daqp"] = summary(t)
    return {**out, "max_v0_gap_daqp_osqp": v0_gap}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--horizons", type=int, nargs="+", default=list(HORIZONS), help="the Np to time"
    )
    parser.add_argument(
        "--daqp-only",
        action="store_true",
        help="only the interleaved DAQP block (fbmpc-daqp, -general, -refs, bare-daqp)",
    )
    args = parser.parse_args()
    limits = InputLimits()
    S = cone_cap_set(limits)
    report = {
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "input_set": f"cone-cap hull, {S.n_inequalities} facets, {S.n_vertices} vertices",
        "ts": TS,
        "horizons": [],
    }
    print(f"input set: {report['input_set']}; {STEPS} steps per horizon, times in us")
    header = (
        f"{'Np':>3} {'method':<15} {'median':>9} {'p99':>9} {'x bare med':>10} {'x bare p99':>10}"
    )
    for Np in args.horizons:
        result = run_horizon(Np, limits, S, args.daqp_only)
        report["horizons"].append(result)
        base = result["methods"]["bare-daqp"]
        gap = result.get("max_v0_gap_daqp_osqp")
        print(
            f"\nNp = {Np}: constraint active in the plan in "
            f"{100 * result['share_constraint_active_in_plan']:.0f} % of the steps, v0 on the "
            f"boundary in {100 * result['share_v0_on_boundary']:.0f} %"
            + ("" if gap is None else f"; max |v0 daqp - v0 osqp| = {gap:.1e}")
        )
        print(header)
        for name, row in result["methods"].items():
            row["ratio_median_to_bare_daqp"] = row["median_us"] / base["median_us"]
            row["ratio_p99_to_bare_daqp"] = row["p99_us"] / base["p99_us"]
            print(
                f"{Np:>3} {name:<15} {row['median_us']:>9.1f} {row['p99_us']:>9.1f} "
                f"{row['ratio_median_to_bare_daqp']:>10.2f} {row['ratio_p99_to_bare_daqp']:>10.2f}"
            )
        for backend in () if args.daqp_only else ("daqp", "osqp"):  # lag-aware against today's
            lag, today = (
                result["methods"][f"fbmpc-lag-{backend}"],
                result["methods"][f"fbmpc-{backend}"],
            )
            lag["ratio_median_to_fbmpc"] = lag["median_us"] / today["median_us"]
            lag["ratio_p99_to_fbmpc"] = lag["p99_us"] / today["p99_us"]
            print(
                f"{Np:>3} fbmpc-lag-{backend} x fbmpc-{backend}: median "
                f"{lag['ratio_median_to_fbmpc']:.2f}, p99 {lag['ratio_p99_to_fbmpc']:.2f}"
            )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(report, indent=2))
    print(f"\nwrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
