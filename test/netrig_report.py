"""Markdown tables (docs/ros.md, "Two hosts") from the ``two_host_<p>_<r>.json`` files that
``test_two_host.py`` writes: ``python test/netrig_report.py DIR``."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _kb(v: float) -> str:
    return f"{v / 1000:.1f}"


def runs(directory: Path) -> list[dict]:
    found = [json.loads(p.read_text()) for p in sorted(directory.glob("two_host_*.json"))]
    for r, p in zip(found, sorted(directory.glob("two_host_*.json")), strict=True):
        r["placement"] = p.stem.split("_")[2]
    return sorted(found, key=lambda r: (r["placement"], r["rate_mbit"]))


def missions_table(found: list[dict]) -> str:
    lines = [
        "| placement | link | converged | error | mission (sim s) | vs one host | wall s "
        "| robot->base on the veth | odom latency median / p95 | dwell record latency median "
        "| goal latency median | qdisc drops |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in found:
        one = r["one_host"]
        lat = r["latency_ms"]

        def ms(topic: str, key: str = "median", lat=lat) -> str:
            return f"{lat[topic][key]:.0f}" if lat[topic].get("n") else "-"

        err = "-" if r["error_m"] is None else f"{r['error_m'] * 100:.1f} cm"
        lines.append(
            f"| ({r['placement']}) | {r['rate_mbit']:g} Mbit/s | "
            f"{'yes' if r['stop_reason'] == 'converged' else r['stop_reason']} | {err} | "
            f"{r['sim_s']:.0f} | {r['sim_s'] / one['sim_s']:.2f}x | {r['mission_wall_s']:.0f} | "
            f"{_kb(r['link_robot_to_base_bytes_per_wall_s'])} kB/s | "
            f"{ms('/odom')} / {ms('/odom', 'p95')} ms | {ms('/gamma_camera/dwell')} ms | "
            f"{ms('/goal_pose')} ms | {r['link']['robot']['qdisc_drops']} |"
        )
    return "\n".join(lines)


def topics_table(found: list[dict]) -> str:
    """kB per wall second each topic put on the link (its bytes x the subscribing processes on
    the far side, in parentheses); topics that stayed on their host: '-' and their local rate."""
    cols = [(r["placement"], r["rate_mbit"]) for r in found]
    topics = sorted({t for r in found for t in r["topics"]})
    head = "| topic | from | " + " | ".join(f"({p}) {m:g} Mbit/s" for p, m in cols) + " |"
    lines = [head, "|---|---|" + "---|" * len(cols)]
    for topic in topics:
        cells = []
        by_placement = {
            r["placement"]: r["topics"][topic]["from"] for r in found if topic in r["topics"]
        }
        origin = " / ".join(sorted({f"({p}) {h}" for p, h in by_placement.items()}))
        if len(set(by_placement.values())) == 1:
            origin = next(iter(by_placement.values()))
        for r in found:
            t = r["topics"].get(topic)
            if t is None:
                cells.append("-")
            elif t["crosses"]:
                cells.append(f"**{_kb(t['link_bytes_per_wall_s'])}** (x{t['copies']})")
            else:
                cells.append(f"- ({_kb(t['bytes_per_wall_s'])} local)")
        lines.append(f"| `{topic}` | {origin} | " + " | ".join(cells) + " |")
    payload = [sum(t["link_bytes_per_wall_s"] for t in r["topics"].values()) for r in found]
    veth = [
        (r["link"]["robot"]["tx_bytes"] + r["link"]["base"]["tx_bytes"]) / r["mission_wall_s"]
        for r in found
    ]
    lines.append("| all topics, payload | both | " + " | ".join(_kb(v) for v in payload) + " |")
    lines.append("| veth, both ways (headers, discovery, acks) | both | "
                 + " | ".join(_kb(v) for v in veth) + " |")  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    found = runs(Path(sys.argv[1]))
    print(missions_table(found))
    print()
    print(topics_table(found))
