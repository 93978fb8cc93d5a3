"""``gamma-loc beyond table1|multisource``: the beyond-the-paper measurements (docs/beyond.md).

    gamma-loc beyond table1      [--tests ...] [--trials 3] [--free-fraction 0.6] [--jobs 2]
    gamma-loc beyond multisource [--trials 20] [--scenario cube15_three_cs137] [--jobs 2]

``table1``: on the Table I scenarios, the paper-faithful occupancy map against the joint 3D
list-mode MLEM and the APSL point-source fit on the same stop-and-dwell data, and both of ours
on free-moving data (the same path, patrolled without stopping for a fraction of the time).
``multisource``: the multi-source active search on the 3-source version of the Table II space.
Both write ``beyond_<campaign>.json`` (summary), ``.md`` (tables) and ``_trials.jsonl`` into
``--out``; ``--json`` prints the summary on stdout. ``multisource`` also appends each trial's
record to ``_trials.partial.jsonl`` as it finishes (a campaign cut short keeps what it ran).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict, is_dataclass
from pathlib import Path

from gamma_loc.cli.errors import CliError, InputError

HELP = "beyond the paper: free-moving, 3D MLEM, point-source fits, multi-source search"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="campaign", metavar="table1|multisource")
    sub.required = True
    t = sub.add_parser("table1", help="Table I: occupancy vs mlem3d vs fit; stop vs free-moving")
    t.add_argument("--tests", nargs="+", default=None, help="Table I scenario files or names")
    t.add_argument("--trials", type=int, default=3, help="simulated missions per test (3)")
    t.add_argument(
        "--free-fraction",
        type=float,
        default=0.6,
        help="free-moving time / stop-and-dwell time (0.6)",
    )
    m = sub.add_parser("multisource", help="multi-source active search, 3-source Table II space")
    m.add_argument("--trials", type=int, default=20, help="seeded missions (20)")
    m.add_argument("--scenario", default="cube15_three_cs137", help="scenario file or name")
    m.add_argument("--time-limit", type=float, default=3600.0, help="mission time limit, s")
    m.add_argument(
        "--free-moving",
        action="store_true",
        help="image while driving between waypoints (no dwells)",
    )
    for q in (t, m):
        q.add_argument(
            "--jobs",
            type=int,
            default=min(2, os.cpu_count() or 1),
            help="worker processes (default: 2 or the CPU count)",
        )
        q.add_argument("--seed", type=int, default=0, help="campaign seed (0)")
        q.add_argument("--out", default="eval_out", help="output directory (eval_out)")
        q.add_argument("--json", action="store_true", help="print the summary JSON on stdout")
        q.add_argument("--no-progress", action="store_true", help="no progress bar")


def _jsonable(obj):
    if is_dataclass(obj):
        return {k: _jsonable(v) for k, v in asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    return obj


def _campaign(
    args: argparse.Namespace, trial, tasks, warmup, label: str, summarize, settings, partial=None
):
    """Run the trials (``args.jobs`` workers); returns (records, timing, summary). With
    ``partial`` (a path) each record is appended there as its trial finishes, so that a campaign
    cut short on a loaded machine still leaves the trials it ran."""
    from gamma_loc.eval.campaign import run_tasks

    on_result = None
    if partial is not None:
        partial.write_text("")

        def on_result(_i: int, record: dict) -> None:
            with partial.open("a") as f:
                f.write(json.dumps(record, default=float) + "\n")

    records, timing = run_tasks(
        trial, tasks, args.jobs, warmup, label, not args.no_progress, on_result
    )
    summary = summarize(records, settings)
    summary["settings"] = _jsonable(settings)
    summary["timing"] = timing.as_dict()
    return records, timing, summary


def _write_jsonl(path: Path, records: list[dict]) -> None:
    with path.open("w") as f:
        for r in records:
            f.write(json.dumps(r, default=float) + "\n")


def run(args: argparse.Namespace) -> int:
    if args.trials < 1:
        raise CliError(f"--trials must be >= 1, got {args.trials}")
    if args.jobs < 1:
        raise CliError(f"--jobs must be >= 1, got {args.jobs}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(out, f"cannot create the output directory: {err.strerror}") from None
    runner = run_table1 if args.campaign == "table1" else run_multisource
    summary = runner(args, out)
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    return 0


def run_table1(args: argparse.Namespace, out: Path) -> dict:
    from gamma_loc.eval import beyond
    from gamma_loc.eval.scenarios import load_passive_test
    from gamma_loc.sim.scenario import ScenarioError, find_scenario

    try:
        settings = beyond.BeyondSettings(seed=args.seed, free_fraction=args.free_fraction)
    except ValueError as err:
        raise CliError(f"--free-fraction: {err}") from None
    names = args.tests or list(beyond.DEFAULT_TESTS)
    tests = []
    for name in names:
        try:
            tests.append(load_passive_test(find_scenario(name)))
        except ScenarioError as err:
            raise CliError(str(err)) from None
    print("beyond table1: calibrating the response per isotope ...", file=sys.stderr)
    beyond.calibrate([i for t in tests for i in t.isotopes], settings)
    tasks = [beyond.Table1Task(t.file, i, settings) for i in range(args.trials) for t in tests]
    records, timing, summary = _campaign(
        args,
        beyond.run_table1_trial,
        tasks,
        beyond.warmup,
        "beyond table1",
        beyond.summarize_table1,
        settings,
    )
    (out / "beyond_table1.json").write_text(json.dumps(summary, indent=2, default=float))
    md = (
        "# Beyond the paper on Table I (localization error, m; mean over trials)\n\n"
        + beyond.table1_markdown(summary)
        + f"\n{args.trials} trials per test, seed {args.seed}, free-moving for "
        f"{args.free_fraction:g} of the stop-and-dwell time. Wall {timing.wall_s:.0f} s, CPU "
        f"{timing.cpu_s:.0f} s on {timing.jobs} worker(s).\n"
    )
    (out / "beyond_table1.md").write_text(md)
    _write_jsonl(out / "beyond_table1_trials.jsonl", records)
    print(
        f"wrote {out}/beyond_table1.json, .md, _trials.jsonl; wall {timing.wall_s:.0f} s",
        file=sys.stderr,
    )
    return summary


def run_multisource(args: argparse.Namespace, out: Path) -> dict:
    from gamma_loc.calibration import calibrate_response
    from gamma_loc.eval import beyond_active
    from gamma_loc.sim.scenario import ScenarioError, find_scenario, load_scenario

    try:
        scenario = load_scenario(find_scenario(args.scenario))
    except ScenarioError as err:
        raise CliError(str(err)) from None
    if not scenario.sources:
        raise CliError(f"{scenario.path}: sources: a search needs at least one source")
    if not args.time_limit > 0:
        raise CliError(f"--time-limit must be > 0 s, got {args.time_limit}")
    settings = beyond_active.MultiCampaignSettings(
        scenario=str(scenario.path),
        seed=args.seed,
        time_limit_s=args.time_limit,
        free_moving=bool(args.free_moving),
    )
    print("beyond multisource: calibrating the response ...", file=sys.stderr)
    for iso in dict.fromkeys(s.isotope.name for s in scenario.sources):
        calibrate_response(iso, settings.imaging, settings.model)
    tasks = [beyond_active.SearchTask(settings, i) for i in range(args.trials)]
    tag = "multisource_free" if args.free_moving else "multisource"
    records, timing, summary = _campaign(
        args,
        beyond_active.run_search_trial,
        tasks,
        beyond_active.warmup,
        "multi-source search",
        beyond_active.summarize,
        settings,
        partial=out / f"beyond_{tag}_trials.partial.jsonl",
    )
    (out / f"beyond_{tag}.json").write_text(json.dumps(summary, indent=2, default=float))
    (out / f"beyond_{tag}.md").write_text(beyond_active.markdown(summary, timing))
    _write_jsonl(out / f"beyond_{tag}_trials.jsonl", records)
    print(
        f"wrote {out}/beyond_{tag}.json, .md, _trials.jsonl; wall {timing.wall_s:.0f} s",
        file=sys.stderr,
    )
    return summary
