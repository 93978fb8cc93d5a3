"""``gamma-loc eval active|passive``: the paper's Table II and Table I campaigns.

    gamma-loc eval active  [--trials 100] [--modes 1,2,4,adaptive] [--jobs 2] [--out DIR] [--json]
    gamma-loc eval passive [--tests table1_1sm ...] [--trials 5] [--jobs 2] [--out DIR] [--json]

Both write into ``--out`` (default ``out/eval/``): the summary JSON (DESIGN.md s.6 keys plus the
settings, the timing and the paper's numbers), a markdown table in the paper's layout, one JSON
line per trial, and PNG figures. ``--json`` also prints the summary on stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict
from pathlib import Path

from gamma_loc.cli.errors import CliError, InputError
from gamma_loc.mapping.occupancy.algorithm1 import ALPHA_MODES, DEFAULT_ALPHA_MODE

HELP = "Table II (active) / Table I (passive) campaigns"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="campaign", metavar="active|passive")
    sub.required = True
    a = sub.add_parser("active", help="Table II: fixed vs adaptive step sizes (full physics)")
    a.add_argument("--trials", type=int, default=100, help="trials per step mode (100)")
    a.add_argument("--modes", default="1,2,4,adaptive", help="comma list: metres or 'adaptive'")
    a.add_argument("--scenario", default="cube15_cs137_500uci", help="scenario file or name")
    a.add_argument("--min-cones", type=int, default=None, help="dwell until this many cones")
    a.add_argument("--min-dwell", type=float, default=None, help="shortest dwell, s")
    a.add_argument("--max-dwell", type=float, default=None, help="longest dwell, s")
    a.add_argument("--time-limit", type=float, default=1800.0, help="mission time limit, s")
    a.add_argument(
        "--q0",
        default="counts",
        help="planner's Q0: 'counts' (online, the node default), 'camera', or photons/s",
    )
    a.add_argument("--standoff", type=float, default=None, help="planner stand-off, m")
    a.add_argument("--figures", type=int, default=3, help="sample trials drawn as PNG (3)")
    p = sub.add_parser("passive", help="Table I: our map vs the count-based baseline")
    p.add_argument("--tests", nargs="+", default=None, help="Table I scenario files or names")
    p.add_argument("--trials", type=int, default=5, help="simulated runs per test (5)")
    for q in (a, p):
        q.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                       help="worker processes (default: 2 or the CPU count)")  # fmt: skip
        q.add_argument("--seed", type=int, default=0, help="campaign seed (0)")
        q.add_argument("--alpha-mode", choices=ALPHA_MODES, default=DEFAULT_ALPHA_MODE,
                       help="Algorithm 1 weights (docs/mapping.md)")  # fmt: skip
        q.add_argument("--out", default="out/eval", help="output directory (out/eval)")
        q.add_argument("--json", action="store_true", help="print the summary JSON on stdout")
        q.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    if getattr(args, "trials", 1) < 1:
        raise CliError(f"--trials must be >= 1, got {args.trials}")
    if args.jobs < 1:
        raise CliError(f"--jobs must be >= 1, got {args.jobs}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(out, f"cannot create the output directory: {err.strerror}") from None
    summary = run_active(args, out) if args.campaign == "active" else run_passive(args, out)
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0


def _saver(path: Path):
    """``on_result`` for :func:`run_tasks`: each record appended as it finishes, so that an
    interrupted campaign on a loaded machine keeps what it measured (summarise the file with the
    campaign's ``summarize``)."""
    path.unlink(missing_ok=True)

    def keep(_i: int, record: dict) -> None:
        with path.open("a") as f:
            f.write(json.dumps(record) + "\n")

    return keep


def _write_jsonl(path: Path, records: list[dict]) -> None:
    with path.open("w") as f:
        for r in records:
            f.write(json.dumps(r) + "\n")


def run_active(args: argparse.Namespace, out: Path) -> dict:
    from gamma_loc.eval import active, figures
    from gamma_loc.eval.campaign import run_tasks
    from gamma_loc.eval.sensor import DwellPolicy
    from gamma_loc.sim.scenario import ScenarioError

    try:
        modes = active.parse_modes(args.modes)
    except ValueError as err:
        raise CliError(f"--modes: {err}") from None
    try:
        scenario = active.load_active_scenario(args.scenario)
    except (ScenarioError, ValueError) as err:
        raise CliError(str(err)) from None
    dwell = active.ActiveSettings().dwell
    changes = {
        "min_cones": args.min_cones,
        "min_dwell_s": args.min_dwell,
        "max_dwell_s": args.max_dwell,
    }
    try:
        dwell = DwellPolicy(
            **{**asdict(dwell), **{k: v for k, v in changes.items() if v is not None}}
        )
    except ValueError as err:
        raise CliError(f"dwell policy: {err}") from None
    if not args.time_limit > 0:
        raise CliError(f"--time-limit must be > 0 s, got {args.time_limit}")
    q0: float | str = args.q0
    if q0 not in ("counts", "camera"):
        try:
            q0 = float(q0)
        except ValueError:
            raise CliError(f"--q0: expected 'counts', 'camera' or a number, got {q0!r}") from None
        if not q0 > 0:
            raise CliError(f"--q0 must be > 0 photons/s, got {q0}")
    if args.standoff is not None and not 0 <= args.standoff <= 10:
        raise CliError(f"--standoff must be in [0, 10] m, got {args.standoff}")
    settings = active.ActiveSettings(
        scenario=scenario.path,
        seed=args.seed,
        dwell=dwell,
        time_limit_s=args.time_limit,
        q0=q0,
        standoff_m=args.standoff,
        alpha_mode=args.alpha_mode,
    )
    # Interleave modes so that a partial run (Ctrl-C) has every mode in it.
    tasks = [active.TrialTask(settings, m, i) for i in range(args.trials) for m in modes]
    print(
        f"Table II: {args.trials} trials x {len(modes)} modes on {args.jobs} worker(s), "
        f"scenario {scenario.name}",
        file=sys.stderr,
    )
    partial = out / "table2_trials.partial.jsonl"
    records, timing = run_tasks(
        active.run_trial, tasks, args.jobs, active.warmup, "Table II", not args.no_progress,
        on_result=_saver(partial),
    )  # fmt: skip
    partial.unlink()
    summary = active.summarize(records, modes)
    summary["settings"] = _settings_dict(settings)
    summary["timing"] = timing.as_dict()
    summary["paper"] = {m: active.PAPER_TABLE2[m] for m in modes if m in active.PAPER_TABLE2}
    (out / "table2.json").write_text(json.dumps(summary, indent=2))
    (out / "table2.md").write_text(_active_markdown(summary, args))
    _write_jsonl(out / "table2_trials.jsonl", records)
    for k in range(min(args.figures, args.trials)):
        figures.trajectories_by_mode(
            records, k, out / f"trajectories_trial{k}.png", scenario.bounds
        )
    print(
        f"wrote {out}/table2.json, table2.md, table2_trials.jsonl; "
        f"wall {timing.wall_s:.0f} s, CPU {timing.cpu_s:.0f} s",
        file=sys.stderr,
    )
    return summary


def _active_markdown(summary: dict, args: argparse.Namespace) -> str:
    from gamma_loc.eval import active

    t = summary["timing"]
    return (
        "# Table II (ours / paper)\n\n"
        + active.markdown_table(summary)
        + f"\n{args.trials} trials per mode, seed {args.seed}; means and standard deviations over "
        "the successful trials. Wall time "
        f"{t['wall_s']:.0f} s, CPU time {t['cpu_s']:.0f} s on {t['jobs']} worker(s).\n"
    )


def run_passive(args: argparse.Namespace, out: Path) -> dict:
    from gamma_loc.eval import figures, passive
    from gamma_loc.eval.campaign import run_tasks
    from gamma_loc.eval.scenarios import load_passive_test
    from gamma_loc.sim.scenario import ScenarioError, find_scenario

    names = args.tests or list(passive.DEFAULT_TESTS)
    tests = []
    for name in names:
        try:
            tests.append(load_passive_test(find_scenario(name)))
        except ScenarioError as err:
            raise CliError(str(err)) from None
    settings = passive.PassiveSettings(seed=args.seed, alpha_mode=args.alpha_mode)
    print("Table I: calibrating the baseline's count models on the camera ...", file=sys.stderr)
    models = passive.calibrate_models(tests, settings.imaging)
    tasks = []
    for t in tests:
        m = {iso: models[(iso, float(t.world.background_cps))] for iso in t.isotopes}
        tasks += [passive.PassiveTask(t.file, i, settings, m) for i in range(args.trials)]
    partial = out / "table1_trials.partial.jsonl"
    records, timing = run_tasks(
        passive.run_passive_trial, tasks, args.jobs, passive.warmup, "Table I",
        not args.no_progress, on_result=_saver(partial),
    )  # fmt: skip
    partial.unlink()
    summary = passive.summarize(records)
    summary["settings"] = _settings_dict(settings)
    summary["count_models"] = {f"{k[0]}@{k[1]:g}cps": asdict(v) for k, v in models.items()}
    summary["timing"] = timing.as_dict()
    (out / "table1.json").write_text(json.dumps(summary, indent=2))
    md = (
        "# Table I (ours: mean ± std over trials; paper: one run each)\n\n"
        + passive.markdown_table(summary)
        + f"\n{args.trials} simulated runs per test, seed {args.seed}. Errors in metres. "
        f"Wall time {timing.wall_s:.0f} s, CPU time {timing.cpu_s:.0f} s on {timing.jobs} "
        "worker(s).\n"
    )
    (out / "table1.md").write_text(md)
    _write_jsonl(out / "table1_trials.jsonl", records)
    for t in tests:
        first = next(r for r in records if r["test"] == t.name)
        figures.passive_map_figure(
            first, t.bounds, out / f"table1_{t.name}.png", t.world.obstacles
        )
    print(f"wrote {out}/table1.json, table1.md, table1_trials.jsonl", file=sys.stderr)
    return summary


def _settings_dict(settings) -> dict:
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        if isinstance(v, float | int | str | bool) or v is None:
            return v
        return str(v)

    return clean(asdict(settings))
