"""``gamma-loc bench [--json] [--only NAME ...] [--quick]``."""

from __future__ import annotations

import argparse
import json
import sys

from gamma_loc.cli.errors import CliError
from gamma_loc.eval.bench import BenchResult, available

HELP = "performance benchmarks beside plain-numpy references"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these benchmarks")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (smoke run)")


def run(args: argparse.Namespace) -> int:
    benches = available()
    names = args.only or list(benches)
    unknown = [n for n in names if n not in benches]
    if unknown:
        raise CliError(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(benches)}")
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
    if args.json:
        out = {"benchmarks": [r.as_dict() for r in results], "not_built": missing}
        print(json.dumps(out, indent=2))
    else:
        print(f"{'benchmark':<28} {'value':>12} {'reference':>12} {'unit':<5} {'ratio':>7} target")
        for r in results:
            ok = {None: "-", True: "met", False: "MISSED"}[r.meets_target]
            tgt = f"{r.target:g} ({ok})" if r.target is not None else "-"
            print(
                f"{r.name:<28} {r.value:>12.4g} {r.reference_value:>12.4g} {r.unit:<5} "
                f"{r.ratio:>7.2f} {tgt}"
            )
    return 0
