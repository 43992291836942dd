"""What ``gs sweep`` does (its parser: :mod:`groundstation.cli.sweep`): many in-process runs
on Dask, resumable; ``gs sweep report``: statistics."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from groundstation.errors import UsageError
from groundstation.sweep.engine import (
    ProgressReport,
    SweepError,
    calibrate,
    format_duration,
    keyed_runs,
    run_sweep,
)
from groundstation.sweep.report import ReportError, build_report, format_markdown, report_json
from groundstation.sweep.runs import SETTING_NAMES, process_code_version
from groundstation.sweep.spec import DEFAULT_ERROR_BOUND_M, SweepSpec, SweepSpecError, load_spec
from groundstation.sweep.store import ResultsStore


def run(args: argparse.Namespace) -> int:
    """``gs sweep SPEC`` or ``gs sweep report RESULTS``."""
    if args.spec == "report":
        if not args.results:
            raise UsageError("gs sweep report needs the results folder: gs sweep report RESULTS")
        return report(args)
    if args.results:
        raise UsageError(f"unexpected argument {args.results!r} (gs sweep SPEC [options])")
    try:
        spec = load_spec(args.spec)
    except SweepSpecError as exc:
        raise UsageError(str(exc)) from exc
    for name in ("workers", "batch"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise UsageError(f"--{name} = {value}: must be at least 1")
    out = Path(args.out) if args.out else spec.path.parent / "results" / spec.path.stem
    if args.dry_run:
        return dry_run(spec, out, args)
    progress = ProgressReport(f"sweep {spec.name}")
    try:
        outcome = run_sweep(
            spec,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            batch_runs=args.batch,
            retries=args.retries,
            retry_errors=args.retry_errors,
            progress=progress,
        )
    except SweepError as exc:
        raise UsageError(str(exc)) from exc
    finally:
        progress.close()
    print(
        f"sweep {spec.name}: {outcome.total} runs, {outcome.skipped} already done, "
        f"{outcome.flown} flown ({outcome.errors} errors, {outcome.failed} failed) in "
        f"{format_duration(outcome.wall_time_s)} on {outcome.workers} workers, "
        f"{outcome.batches} tasks; results in {out}"
    )
    if outcome.flown or not (out / "summary.md").exists():
        _write_summary(spec, out)
    return 0


def dry_run(spec: SweepSpec, out: Path, args: argparse.Namespace) -> int:
    """Print the count of runs (and of those already done) and a time estimate."""
    version = process_code_version()
    runs = keyed_runs(spec, version)
    done = ResultsStore(out).done_keys()
    pending = [r for r in runs if r[0] not in done]
    mode = "grid" if spec.samples is None else f"{spec.samples} random draws"
    print(
        f"sweep {spec.name}: {len(runs)} runs ({mode} over {', '.join(spec.varying)}; "
        f"{spec.duplicates} duplicates dropped), {len(runs) - len(pending)} already in {out}"
    )
    if not pending:
        return 0
    per_run, _ = calibrate(pending, version)
    workers = args.workers or _cores()
    where = f"--scheduler {args.scheduler}" if args.scheduler else f"{workers} local workers"
    print(
        f"calibration: {min(3, len(pending))} runs here, {per_run:.2f} s per run; estimate "
        f"for {len(pending)} runs on {where}: {format_duration(per_run * len(pending) / workers)}"
        + ("" if not args.scheduler else " (counting one worker per local core)")
    )
    return 0


def report(args: argparse.Namespace) -> int:
    """Print (and write beside the results) the statistics of a results folder."""
    store = ResultsStore(args.results)
    spec = _stored_spec(store)
    rows = store.read_rows()
    if spec is not None:
        kept = spec_rows(spec, rows)
        if len(kept) < len(rows):
            print(
                f"{len(rows) - len(kept)} rows left out: runs no longer in the sweep file, "
                "or flown again since",
                file=sys.stderr,
            )
        rows = kept
    by = args.by.split(",") if args.by else list(spec.group_by if spec else ("controller", "set"))
    bound = spec.error_bound_m if spec else DEFAULT_ERROR_BOUND_M
    name = spec.name if spec else Path(args.results).name
    baseline = None
    if args.baseline:
        baseline = [_value(v) for v in args.baseline.split(",")]
        if len(baseline) != len(by):
            raise UsageError(f"--baseline {args.baseline!r}: give one value per --by setting")
    try:
        result = build_report(
            rows,
            name=name,
            by=by,
            compare=args.compare,
            metric=args.metric,
            error_bound_m=bound,
            baseline=baseline,
        )
    except ReportError as exc:
        raise UsageError(f"{args.results}: {exc}") from exc
    text = format_markdown(result)
    if args.json:
        json.dump(report_json(result), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(text)
    if args.plot:
        from groundstation.sweep.plots import box_plot, heat_maps

        stream = sys.stderr if args.json else sys.stdout
        plot_dir = Path(args.plot)
        path = box_plot(rows, by, args.metric, plot_dir / f"{name}-box.png", name)
        print(f"wrote {path}", file=stream)
        if args.heatmap:
            x, _, y = args.heatmap.partition(",")
            if not y:
                raise UsageError(f"--heatmap {args.heatmap!r}: give two settings, X,Y")
            path = heat_maps(rows, x, y, args.metric, plot_dir / f"{name}-heatmap.png", name)
            print(f"wrote {path}", file=stream)
    return 0


def _write_summary(spec: SweepSpec, out: Path) -> None:
    store = ResultsStore(out)
    rows = spec_rows(spec, store.read_rows())
    if not rows:
        return
    result = build_report(rows, name=spec.name, by=spec.group_by, error_bound_m=spec.error_bound_m)
    store.write_text("summary.md", format_markdown(result))
    store.write_text("summary.json", json.dumps(report_json(result), indent=2) + "\n")


def spec_rows(spec: SweepSpec, rows: list[dict]) -> list[dict]:
    """The rows of runs that ``spec`` holds, one per run: a folder may keep runs of an
    earlier version of the file (e.g. draws beyond a lowered ``samples``), and the same
    run flown by other code (another key); the last one flown is taken."""
    wanted = {_identity(s.to_row()) for s in spec.runs}
    latest: dict[tuple, dict] = {}
    for row in rows:
        identity = _identity(row)
        if identity in wanted:
            held = latest.get(identity)
            if held is None or (row["finished_at"] or 0.0) >= (held["finished_at"] or 0.0):
                latest[identity] = row
    return list(latest.values())


def _identity(values: dict) -> tuple:
    ref = values["reference"]
    if Path(ref).suffix.lower() in (".csv", ".toml"):
        ref = Path(ref).name  # the sweep file beside the results names it relative to it
    return (ref, *(values[name] for name in SETTING_NAMES if name != "reference"))


def _value(text: str) -> object:
    """A --baseline value as the setting holds it: a number where it reads as one."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def _stored_spec(store: ResultsStore) -> SweepSpec | None:
    path = store.root / "sweep.toml"
    if not path.is_file():
        return None
    try:
        return load_spec(path)
    except SweepSpecError:
        return None  # the report does not need the runs, only the defaults


def _cores() -> int:
    import os

    return os.cpu_count() or 1
