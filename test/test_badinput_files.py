"""Malformed scenario files, recordings, params files and bags, given to every ``gamma-loc``
command that takes them: exit code 2 and one line on stderr that names the file, no traceback.

Each run is a real ``gamma-loc`` process (a few at a time); see :func:`cases` for which
command meets which malformed kind.
"""

from __future__ import annotations

import gzip
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from ros_harness import ros_env, script_path

GOOD_SCENARIO = """\
bounds: [[0.0, 0.0, 0.0], [5.0, 5.0, 3.0]]
sources:
  - {isotope: Cs-137, activity_uCi: 100.0, position: [2.0, 2.0, 1.0]}
"""


def _write_bag(path: Path) -> None:
    from gamma_loc.listmode import HIT_DTYPE
    from msg_adapters.bag import BagWriter
    from msg_adapters.events import hits_to_pointcloud2
    from msg_adapters.transforms import matrix_to_odometry

    rng = np.random.default_rng(0)
    with BagWriter(path) as w:
        for i in range(60):
            hits = np.zeros(40, HIT_DTYPE)
            hits["event"] = np.arange(40) // 2
            hits["t"] = 100.0 + 0.1 * i
            hits["x"] = rng.uniform(-0.009, 0.009, 40)
            hits["energy"] = rng.uniform(50.0, 700.0, 40)
            t_ns = int((100.0 + 0.1 * i) * 1e9)
            w.write("/gamma_camera/events", hits_to_pointcloud2(hits), t_ns)
            w.write("/odom", matrix_to_odometry(np.eye(4)), t_ns)


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> dict[str, Path]:
    """Malformed inputs by kind."""
    d = tmp_path_factory.mktemp("bad_inputs")
    rng = np.random.default_rng(99)
    f = {
        "yaml_syntax": d / "syntax.yaml",
        "yaml_structure": d / "structure.yaml",
        "yaml_values": d / "values.yaml",
        "yaml_binary": d / "binary.yaml",
        "yaml_missing": d / "missing.yaml",
        "plm_noise": d / "noise.plm",
        "plm_gzip_corrupt": d / "corrupt.plm.gz",
        "plm_empty": d / "empty.plm",
        "plm_missing": d / "missing.plm",
        "bag_noise": d / "noise.mcap",
        "bag_truncated": d / "truncated.mcap",
        "bag_empty_dir": d / "empty_bag",
        "bag_missing": d / "missing.mcap",
    }
    f["yaml_syntax"].write_text("bounds: [[0, 0, 0], [5, 5\nsources: [\n")
    f["yaml_structure"].write_text("bounds: [[0, 0, 0], [5, 5, 5]]\nsources: 5\n")
    f["yaml_values"].write_text(GOOD_SCENARIO.replace("100.0", "-3.0"))
    f["yaml_binary"].write_bytes(b"\xff\xfe\x00" + rng.bytes(300))
    f["plm_noise"].write_bytes(rng.bytes(5000))
    good = gzip.compress(rng.bytes(4000))
    f["plm_gzip_corrupt"].write_bytes(good[: len(good) // 2])
    f["plm_empty"].write_bytes(b"")
    f["bag_noise"].write_bytes(rng.bytes(5000))
    whole = d / "whole.mcap"
    _write_bag(whole)
    data = whole.read_bytes()
    f["bag_truncated"].write_bytes(data[: len(data) * 6 // 10])  # a recorder killed mid-write
    f["bag_empty_dir"].mkdir()
    return f


SCENARIO_KINDS = ["yaml_syntax", "yaml_structure", "yaml_values", "yaml_binary", "yaml_missing"]
PARAMS_KINDS = ["yaml_syntax", "yaml_structure", "yaml_binary", "yaml_missing"]
RECORDING_KINDS = ["plm_noise", "plm_gzip_corrupt", "plm_empty", "plm_missing"]
BAG_KINDS = ["bag_noise", "bag_truncated", "bag_empty_dir", "bag_missing"]

# command -> (argv with {F} for the bad file and {OUT} for a scratch directory, kinds)
COMMANDS: dict[str, tuple[list[str], list[str]]] = {
    "sim-camera": (
        ["sim-camera", "--scenario", "{F}", "--tcp", "0", "--pose", "1,1,1", "--duration", "1"],
        SCENARIO_KINDS,
    ),
    "simulate": (
        [
            "simulate",
            "--scenario",
            "{F}",
            "--pose",
            "1,1,1",
            "--duration",
            "1",
            "--out",
            "{OUT}/o.plm",
        ],
        SCENARIO_KINDS,
    ),
    "eval active": (
        [
            "eval",
            "active",
            "--scenario",
            "{F}",
            "--trials",
            "1",
            "--out",
            "{OUT}",
            "--no-progress",
        ],
        SCENARIO_KINDS,
    ),
    "eval passive": (
        ["eval", "passive", "--tests", "{F}", "--trials", "1", "--out", "{OUT}", "--no-progress"],
        SCENARIO_KINDS,
    ),
    "demo": (["demo", "--scenario", "{F}", "--out", "{OUT}"], SCENARIO_KINDS),
    "up --sim --scenario": (["up", "--sim", "--scenario", "{F}"], SCENARIO_KINDS),
    "up --params": (["up", "--sim", "--params", "{F}"], PARAMS_KINDS),
    "image (recording)": (["image", "{F}"], RECORDING_KINDS),
    "up --replay (recording)": (["up", "--replay", "{F}"], RECORDING_KINDS),
    "image (bag)": (["image", "{F}"], BAG_KINDS),
    "map": (["map", "{F}", "--out", "{OUT}"], BAG_KINDS),
    "play": (["play", "{F}"], BAG_KINDS),
    "up --replay (bag)": (["up", "--replay", "{F}"], BAG_KINDS),
}
ALL_KINDS = {"image (recording)", "image (bag)"}


def cases() -> list[tuple[str, str]]:
    """``image`` meets every recording and bag kind; every other command one kind of its family,
    rotating, so that each kind also meets at least one other command."""
    out = []
    for n, (name, (_, kinds)) in enumerate(COMMANDS.items()):
        chosen = kinds if name in ALL_KINDS else [kinds[n % len(kinds)]]
        out += [(name, k) for k in chosen]
    return out


def _run(argv: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [script_path("gamma-loc"), *argv],
        capture_output=True,
        text=True,
        # generous: an error comes after imports, which took 40 s of wall time (1.7 s CPU) for
        # `map` at load 18, and three run at once
        timeout=900,
        env=ros_env(),
        stdin=subprocess.DEVNULL,
    )


def test_every_command_and_every_kind_is_covered():
    chosen = cases()
    assert {name for name, _ in chosen} == set(COMMANDS)
    kinds = {*SCENARIO_KINDS, *PARAMS_KINDS, *RECORDING_KINDS, *BAG_KINDS}
    assert kinds == {kind for _, kind in chosen}


@pytest.mark.timeout(1200)  # ~20 processes, each importing the whole stack; the machine loaded
def test_malformed_inputs_give_one_line_naming_the_file_and_exit_2(bad, tmp_path):
    jobs = []
    for n, (name, kind) in enumerate(cases()):
        template, _ = COMMANDS[name]
        out = tmp_path / f"out{n}"
        out.mkdir()
        argv = [a.replace("{F}", str(bad[kind])).replace("{OUT}", str(out)) for a in template]
        jobs.append((name, kind, argv))
    with ThreadPoolExecutor(max_workers=3) as pool:
        results = list(pool.map(lambda job: _run(job[2]), jobs))
    failures = []
    for (name, kind, _argv), res in zip(jobs, results, strict=True):
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        path = bad[kind]
        named = bool(lines) and (str(path) in lines[-1] or path.name in lines[-1])
        if res.returncode != 2 or len(lines) != 1 or not named or "Traceback" in res.stderr:
            failures.append(f"{name} <{kind}>: rc {res.returncode}, stderr:\n{res.stderr[-800:]}")
    assert not failures, f"{len(failures)} of {len(jobs)}:\n" + "\n".join(failures)
