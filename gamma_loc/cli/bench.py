"""``gamma-loc bench [--json] [--only NAME ...] [--quick] [--compare FILE]``.

Every run states the machine it ran on (cores, load average before and after, numba threads):
the machine is shared, and a figure means little without the load it was measured under.
``--compare FILE`` reads a saved ``--json`` run and shows each figure's change against it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from gamma_loc.cli.errors import CliError
from gamma_loc.eval.bench import LOWER_IS_BETTER, BenchResult, available

HELP = "performance benchmarks beside plain-numpy references"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these benchmarks")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (smoke run)")
    parser.add_argument(
        "--compare", metavar="FILE", help="a saved `gamma-loc bench --json` run to compare with"
    )


def machine() -> dict:
    """Cores, load average (1, 5, 15 min) and numba's thread count, now."""
    import numba

    return {
        "cores": os.cpu_count(),
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "numba_threads": numba.get_num_threads(),
    }


def load_saved(path: str) -> dict[str, dict]:
    """The benchmarks of a saved ``--json`` run, by name; a bad file is a one-line error."""
    try:
        doc = json.loads(Path(path).read_text())
        rows = {str(b["name"]): b for b in doc["benchmarks"]}
        for b in rows.values():
            float(b["value"])
            str(b["unit"])
    except OSError as err:
        raise CliError(f"--compare {path}: {err.strerror or err}") from err
    except (ValueError, TypeError, KeyError) as err:
        raise CliError(f"--compare {path}: not a `gamma-loc bench --json` run ({err})") from err
    return rows


def change(new: BenchResult, old: dict) -> str:
    """'+12.0 % better' style change of ``new`` against a saved row (same unit only)."""
    if old.get("unit") != new.unit:
        return f"unit {old.get('unit')} -> {new.unit}"
    was = float(old["value"])
    if was <= 0 or not math.isfinite(was):
        return "-"
    factor = was / new.value if new.unit in LOWER_IS_BETTER else new.value / was
    if not math.isfinite(factor) or factor <= 0:
        return "-"
    word = "faster" if factor >= 1 else "slower"
    return f"x{factor:.2f} {word} (was {was:.4g})"


def run(args: argparse.Namespace) -> int:
    benches = available()
    names = args.only or list(benches)
    unknown = [n for n in names if n not in benches]
    if unknown:
        raise CliError(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(benches)}")
    saved = load_saved(args.compare) if args.compare else None
    before = machine()
    results: list[BenchResult] = []
    missing: list[str] = []
    for name in names:
        bench = benches[name]
        if bench is None:
            missing.append(name)
            print(f"{name}: not built yet", file=sys.stderr)
            continue
        print(f"running {name} ...", file=sys.stderr)
        results.append(bench.run(args.quick))
    after = machine()
    host = {"cores": before["cores"], "numba_threads": before["numba_threads"],
            "load_average_before": before["load_average"],
            "load_average_after": after["load_average"]}  # fmt: skip
    if args.json:
        out = {"machine": host, "benchmarks": [r.as_dict() for r in results], "not_built": missing}
        if saved is not None:
            out["compare"] = {
                r.name: change(r, saved[r.name]) for r in results if r.name in saved
            }
        print(json.dumps(out, indent=2))
        return 0
    load = "/".join(f"{v:.1f}" for v in before["load_average"])
    load_after = "/".join(f"{v:.1f}" for v in after["load_average"])
    print(
        f"machine: {host['cores']} cores, numba threads {host['numba_threads']}, load average "
        f"(1/5/15 min) {load} before, {load_after} after"
    )
    header = f"{'benchmark':<40} {'value':>10} {'reference':>10} {'unit':<5} {'ratio':>7} target"
    print(header + ("   vs saved run" if saved is not None else ""))
    for r in results:
        ok = {None: "-", True: "met", False: "MISSED"}[r.meets_target]
        tgt = f"{r.target:g} ({ok})" if r.target is not None else "-"
        line = (
            f"{r.name:<40} {r.value:>10.4g} {r.reference_value:>10.4g} {r.unit:<5} "
            f"{r.ratio:>7.2f} {tgt}"
        )
        if saved is not None:
            line += "   " + (change(r, saved[r.name]) if r.name in saved else "not in saved run")
        print(line)
    return 0
