"""Step-size study: the Table II setting in process, fixed steps against the adaptive step.

    python -m gamma_loc.eval.studies.step_sizes --seeds 4 [--modes 1,2,4,adaptive,adaptive-dwell]

Each trial is a whole mission through the real Monte Carlo camera -> imaging -> map -> planner
loop (``gamma_loc.eval.active.run_trial``: 15 x 15 x 15 m, 500 uCi Cs-137 at the centre, random
start from the trial index, dwell until 50 cones, stop at 0.15 m spread or 30 min). Modes:

- ``1``, ``2``, ``4``: fixed steps (m);
- ``adaptive``: eq. 14-15 with the default units (imaged events/s at 1 m x 1 s, ``steps``);
- ``adaptive-dwell``: eq. 14-15 with the former units (the camera model's incident photons/s at
  1 m x each dwell's duration), for the before/after comparison.

Serial on purpose (one core): the machine is shared. Prints one line per trial and a summary.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from gamma_loc.planning.steps import RANGE_RATE_PLANNER, AdaptiveStep

MODES = ("1", "2", "4", "adaptive", "adaptive-dwell")


def trial_settings(mode: str, seed: int):
    """(ActiveSettings, eval mode) of a study mode."""
    from gamma_loc.eval.active import ActiveSettings

    base = ActiveSettings(seed=seed, keep_trajectory=True)
    if mode == "adaptive-dwell":
        legacy = AdaptiveStep(range_rate=RANGE_RATE_PLANNER, info_time_s=0.0)
        return base.with_(adaptive=legacy, q0="camera"), "adaptive"
    return base, mode


def run_study(modes: list[str], seeds: int, seed: int = 0, out=sys.stdout) -> dict[str, list]:
    from gamma_loc.eval.active import TrialTask, run_trial, warmup

    warmup()
    records: dict[str, list] = {m: [] for m in modes}
    for trial in range(seeds):
        for mode in modes:
            settings, eval_mode = trial_settings(mode, seed)
            rec = run_trial(TrialTask(settings, eval_mode, trial))
            records[mode].append(rec)
            steps = [s for s in rec["steps"] if s is not None]
            print(
                f"trial {trial} {mode:>14}: {rec['stop_reason']:<12} "
                f"wp {rec['waypoints']:3d}  dwell {rec['dwell_min']:5.2f} min  "
                f"dist {rec['distance_m']:5.1f} m  err {_cm(rec['error_cm'])} cm  "
                f"steps {_steps(steps)}  ({rec['wall_s']:.0f} s wall)",
                file=out,
                flush=True,
            )
    print(summary_table(records), file=out)
    return records


def _cm(v: float | None) -> str:
    return "  inf" if v is None else f"{v:5.1f}"


def _steps(steps: list[float]) -> str:
    if not steps:
        return "-"
    head = " ".join(f"{s:.2f}" for s in steps[:3])
    tail = " ".join(f"{s:.2f}" for s in steps[-3:])
    return f"first {head} / last {tail} / mean {np.mean(steps):.2f}"


def _ms(values: list[float]) -> str:
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return "-"
    return f"{np.mean(v):.2f} ({np.std(v):.2f})"


def summary_table(records: dict[str, list]) -> str:
    """Markdown: mean (std) over all trials of a mode, success = converged."""
    lines = [
        "| mode | success | waypoints | dwell (min) | distance (m) | error (cm) | mean step (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for mode, recs in records.items():
        ok = sum(r["success"] for r in recs)
        steps = [float(np.mean([s for s in r["steps"] if s is not None] or [0])) for r in recs]
        lines.append(
            f"| {mode} | {ok}/{len(recs)} | {_ms([r['waypoints'] for r in recs])} | "
            f"{_ms([r['dwell_min'] for r in recs])} | {_ms([r['distance_m'] for r in recs])} | "
            f"{_ms([r['error_cm'] for r in recs])} | {_ms(steps)} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="trials per mode (3)")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed (0)")
    ap.add_argument("--modes", default="1,2,4,adaptive", help=f"comma list of {MODES}")
    args = ap.parse_args(argv)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad or args.seeds < 1:
        print(f"step_study: bad --modes {bad} or --seeds {args.seeds}", file=sys.stderr)
        return 2
    run_study(modes, args.seeds, args.seed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
