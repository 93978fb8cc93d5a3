"""Load: 200,000 hits/s over loopback TCP through ``camera_driver`` into ``mlem_imager``.

A camera stand-in (``helpers/faults_blaster.py``, its own process) streams paced records; the
driver decodes and publishes them, the imager (``assume_static``: one long stay, dwells of 1,000
cones) takes them in. Checked: no record lost anywhere (what the blaster sent = what the
driver decoded and published = what the imager counted), no queue overflow, the queue depth on
/diagnostics; measured: peak RSS of both nodes (psutil) and its growth over the second half.

The suite runs 4 s; ``-m long`` runs the 60 s soak (``GAMMA_LOC_SOAK_S`` to change it) and
prints the figures. This test node subscribes only to /diagnostics, so it adds no load.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from helpers.faults_ros import free_port
from ros_harness import ConsoleProcess, ros_env, spin_until

pytestmark = pytest.mark.ros

RATE = 200_000
BLASTER = Path(__file__).parent / "helpers" / "faults_blaster.py"


def node(name: str, *params: str) -> ConsoleProcess:
    args = ["--ros-args"]
    for p in params:
        args += ["-p", p]
    return ConsoleProcess(name, args)


def run_load(ros_node, seconds: float) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray

    diags: dict[str, list[dict[str, str]]] = {"camera_driver": [], "mlem_imager": []}

    def on_diag(msg) -> None:
        for st in msg.status:
            for name, out in diags.items():
                if st.name.endswith(name):
                    out.append({kv.key: kv.value for kv in st.values})

    ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    port = free_port()
    drv = node(
        "camera_driver", f"port:={port}", "control_port:=0", "reconnect_max_s:=0.2",
        "diagnostics_period:=0.5",
    )  # fmt: skip
    img = node(
        "mlem_imager", "assume_static:=true", "min_cones:=1000", "max_dwell:=5.0",
        "settle_time:=0.0", "min_duration:=0.0", "diagnostics_period:=0.5",
    )  # fmt: skip
    rss: dict[str, list[tuple[float, int]]] = {"camera_driver": [], "mlem_imager": []}
    blaster = None
    try:
        ready = spin_until(
            ros_node,
            lambda: (
                ros_node.count_subscribers("/gamma_camera/events") >= 1
                and diags["camera_driver"]
                and diags["mlem_imager"]
            ),
            timeout=90,
        )
        assert ready, drv.output() + img.output()
        spin_until(ros_node, lambda: False, 1.0)  # the imager's subscription matched both ways
        blaster = subprocess.Popen(
            [sys.executable, str(BLASTER), str(port), str(RATE), str(seconds)],
            stdout=subprocess.PIPE,
            text=True,
            env=ros_env(),
        )
        assert blaster.stdout.readline().startswith("listening"), "blaster did not start"
        procs = {"camera_driver": psutil.Process(drv.pid), "mlem_imager": psutil.Process(img.pid)}
        t0 = time.monotonic()
        while blaster.poll() is None:
            spin_until(ros_node, lambda: False, 0.25)
            for name, p in procs.items():
                rss[name].append((time.monotonic() - t0, p.memory_info().rss))
            assert drv.alive() and img.alive(), drv.output() + img.output()
        sent = json.loads(blaster.stdout.readline())

        # Drain: until both diagnostics count every event (or the imager stops counting).
        def counted(name: str) -> int:
            last_diag = diags[name][-1]
            if name == "camera_driver" and int(last_diag["published_hits"]) < sent["hits"]:
                return -1  # decoded, not yet all published
            return int(last_diag["events"])

        last, since = -1, time.monotonic()
        while time.monotonic() - since < 60.0:
            if spin_until(
                ros_node,
                lambda: min(counted("camera_driver"), counted("mlem_imager")) >= sent["events"],
                0.5,
            ):
                break
            if counted("mlem_imager") != last:
                last, since = counted("mlem_imager"), time.monotonic()
        for name, p in procs.items():
            rss[name].append((time.monotonic() - t0, p.memory_info().rss))
        assert drv.alive() and img.alive(), drv.output() + img.output()
    finally:
        if blaster is not None and blaster.poll() is None:
            blaster.kill()
        drv.stop()
        img.stop()
    d, i = diags["camera_driver"][-1], diags["mlem_imager"][-1]

    def growth(samples: list[tuple[float, int]]) -> int:
        half = [r for t, r in samples if t >= samples[-1][0] / 2]
        return max(half) - half[0]

    return {
        "sent": sent,
        "rate_hits_per_s": sent["hits"] / sent["seconds"],
        "driver": d,
        "imager": i,
        "driver_queue_depth_max": max(int(x["queue_depth"]) for x in diags["camera_driver"]),
        "driver_queue_capacity": int(d["queue_capacity"]),
        "imager_queued_dwells_max": max(int(x["queued_dwells"]) for x in diags["mlem_imager"]),
        "peak_rss_mb": {n: max(r for _, r in s) / 2**20 for n, s in rss.items()},
        "rss_growth_second_half_mb": {n: growth(s) / 2**20 for n, s in rss.items()},
    }


def check_nothing_lost(rep: dict) -> None:
    sent, d, i = rep["sent"], rep["driver"], rep["imager"]
    assert int(d["events"]) == sent["events"] and int(d["hits"]) == sent["hits"], (sent, d)
    assert int(d["bytes_received"]) == sent["bytes"] and d["bytes_skipped"] == "0", d
    assert d["dropped_hits"] == "0", d  # the reader's queue never overflowed
    assert int(d["published_hits"]) == sent["hits"], d
    assert int(i["events"]) == sent["events"] and int(i["hits"]) == sent["hits"], (sent, i)
    assert i["malformed_messages"] == "0" and i.get("garbage_events", "0") == "0", i
    assert int(i["dwells"]) >= 1, i  # it imaged while taking the load
    assert "queue_depth" in d and "queued_dwells" in i


def report(rep: dict) -> str:
    return json.dumps(
        {k: v for k, v in rep.items() if k not in ("driver", "imager")}
        | {
            "imager_dwells": rep["imager"]["dwells"],
            "driver_published_messages": rep["driver"]["published_messages"],
        },
        indent=1,
    )


def test_load_short_200k_hits_per_s(ros_node):
    rep = run_load(ros_node, seconds=4.0)
    print("\n" + report(rep))
    check_nothing_lost(rep)


@pytest.mark.long
@pytest.mark.timeout(1800)
def test_load_soak_200k_hits_per_s_for_60_s(ros_node):
    seconds = float(os.environ.get("GAMMA_LOC_SOAK_S", "60"))
    rep = run_load(ros_node, seconds=seconds)
    print("\n" + report(rep))
    check_nothing_lost(rep)
    # Bounded memory: no node keeps growing once it is in its stride.
    for name, mb in rep["rss_growth_second_half_mb"].items():
        assert mb < 100.0, (name, rep["rss_growth_second_half_mb"], rep["peak_rss_mb"])
