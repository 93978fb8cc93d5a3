"""Paired Table II variants: the same trials (starts and camera seeds) under changed settings.

    python -m gamma_loc.eval.studies.table2_variants --trials 20 --mode adaptive \
        --variant base: --variant standoff1:standoff_m=1.0 --variant listing:alpha_mode=listing

A variant is ``NAME:key=value,key=value`` over :class:`gamma_loc.eval.active.ActiveSettings`
fields (``standoff_m``, ``stop_sigma_m``, ``stop_rule``, ``alpha_mode``, ``time_limit_s``) and
the dwell policy's (``min_cones``, ``min_dwell_s``, ``max_dwell_s``, as ``dwell.min_cones``) and
the adaptive step's (``adaptive.approach_ratio=0`` is the paper's planner without the straight
approach, ``adaptive.approach_margin``, ``adaptive.near_ratio``, ``adaptive.info_time_s``, ...).
Every variant runs trials ``0 .. trials-1`` of the campaign seed, so the differences are paired:
the summary prints each variant's means over all trials and its mean paired difference from the
first variant with the standard error. Records go to ``--out`` (JSONL, one line per trial).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

FIELDS = ("waypoints", "error_cm", "dwell_min", "distance_m", "paper_distance_m")


def _value(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def parse_variant(text: str, base):
    """``NAME:k=v,...`` -> (name, ActiveSettings)."""
    name, _, body = text.partition(":")
    settings = base
    for item in filter(None, (p.strip() for p in body.split(","))):
        key, _, raw = item.partition("=")
        value = _value(raw)
        if key.startswith("dwell."):
            field = key.removeprefix("dwell.")
            if field == "min_cones":
                value = int(value)
            settings = settings.with_(dwell=replace(settings.dwell, **{field: value}))
        elif key.startswith("adaptive."):
            field = key.removeprefix("adaptive.")
            settings = settings.with_(adaptive=replace(settings.adaptive, **{field: value}))
        else:
            settings = settings.with_(**{key: value})
    return name, settings


def paired(records: dict[str, list[dict]], first: str, name: str, key: str) -> str:
    a = {r["trial"]: r.get(key) for r in records[first]}
    d = [r.get(key) - a[r["trial"]] for r in records[name]
         if r.get(key) is not None and a.get(r["trial"]) is not None]  # fmt: skip
    if len(d) < 2:
        return "-"
    return f"{np.mean(d):+.2f} ± {np.std(d, ddof=1) / math.sqrt(len(d)):.2f}"


def summary(records: dict[str, list[dict]]) -> str:
    names = list(records)
    lines = ["| variant | success | " + " | ".join(FIELDS) + " | median err |",
             "|---|---|" + "---|" * (len(FIELDS) + 1)]  # fmt: skip
    for n in names:
        recs = records[n]
        ok = sum(r["success"] for r in recs)
        cells = []
        for k in FIELDS:
            v = [r[k] for r in recs if r.get(k) is not None]
            mean = f"{np.mean(v):.2f}" if v else "-"
            cells.append(mean if n == names[0] else f"{mean} ({paired(records, names[0], n, k)})")
        errs = [r["error_cm"] for r in recs if r.get("error_cm") is not None]
        med = f"{np.median(errs):.2f}" if errs else "-"
        lines.append(f"| {n} | {ok}/{len(recs)} | " + " | ".join(cells) + f" | {med} |")
    return "\n".join(lines)


def load_records(paths: list[str], baseline: str | None = None) -> dict[str, list[dict]]:
    """Saved records by variant (the baseline first; a trial run twice keeps its last record)."""
    by: dict[str, dict[int, dict]] = {}
    for path in paths:
        for line in Path(path).read_text().splitlines():
            rec = json.loads(line)
            by.setdefault(rec["variant"], {})[rec["trial"]] = rec
    names = sorted(by, key=lambda n: n != baseline)
    return {n: [by[n][t] for t in sorted(by[n])] for n in names}


def table2_report(path: str) -> str:
    """``eval active``'s table, its paired comparison and per-mode notes from saved trials (a
    campaign cut short included: every mode is summarised over the trials it has)."""
    from gamma_loc.eval import active

    records = [json.loads(line) for line in Path(path).read_text().splitlines() if line]
    modes = [m for m in active.MODES if any(r["mode"] == m for r in records)]
    counts = {m: sum(r["mode"] == m for r in records) for m in modes}
    return (active.markdown_table(active.summarize(records, modes)) + f"\ntrials: {counts}\n\n"
            + active.mode_notes(records, modes) + "\n" + active.paired_markdown(records, modes))


def main(argv: list[str] | None = None) -> int:
    from gamma_loc.eval.active import ActiveSettings, TrialTask, run_trial, warmup
    from gamma_loc.eval.campaign import run_tasks

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--first-trial", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mode", default="adaptive", help="'adaptive' or a fixed step in m")
    ap.add_argument("--variant", action="append", default=[], help="NAME:key=value,...")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="out/table2_variants.jsonl")
    ap.add_argument("--report", nargs="*", help="print the table of saved JSONL files (no runs)")
    ap.add_argument("--baseline", help="with --report: the variant the differences are from")
    ap.add_argument("--table2", help="print Table II, paired rows and notes of an eval active "
                    "trials JSONL (table2_trials[.partial].jsonl), no runs")  # fmt: skip
    args = ap.parse_args(argv)
    if args.table2:
        print(table2_report(args.table2))
        return 0
    if args.report:
        print(summary(load_records(args.report, args.baseline)))
        return 0
    base = ActiveSettings(seed=args.seed, alpha_mode="counts", keep_trajectory=True)
    variants = [parse_variant(v, base) for v in (args.variant or ["base:"])]
    trials = range(args.first_trial, args.first_trial + args.trials)
    tasks = [(n, TrialTask(s, args.mode, i)) for i in trials for n, s in variants]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def keep(i: int, rec: dict) -> None:
        with out.open("a") as f:
            f.write(json.dumps({"variant": tasks[i][0], **rec}) + "\n")

    results, timing = run_tasks(run_trial, [t for _, t in tasks], args.jobs, warmup,
                                "variants", on_result=keep)  # fmt: skip
    records: dict[str, list[dict]] = {n: [] for n, _ in variants}
    for (n, _), rec in zip(tasks, results, strict=True):
        records[n].append(rec)
    print(summary(records))
    print(f"{timing.wall_s:.0f} s wall, {timing.cpu_s:.0f} s CPU, jobs {timing.jobs}",
          file=sys.stderr)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
