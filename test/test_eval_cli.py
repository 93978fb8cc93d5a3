"""``gamma-loc eval active|passive``: outputs, the DESIGN.md s.6 JSON keys, bad input."""

from __future__ import annotations

import json

import yaml
from ros_harness import run_cli

MODE_KEYS = {"trials", "success_rate", "waypoints_mean", "waypoints_std", "error_cm_mean",
             "error_cm_std", "dwell_min_mean", "dwell_min_std", "distance_m_mean",
             "distance_m_std"}  # fmt: skip


def test_eval_active_writes_table_json_and_figures(tmp_path):
    out = tmp_path / "t2"
    res = run_cli(["eval", "active", "--trials", "1", "--modes", "4", "--jobs", "1", "--out",
                   out, "--time-limit", "120",
                   "--json", "--no-progress", "--figures", "1"], timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert set(summary["modes"]) == {"4"} and set(summary["modes"]["4"]) >= MODE_KEYS
    assert summary["modes"]["4"]["trials"] == 1
    assert summary["timing"]["jobs"] == 1 and summary["timing"]["wall_s"] > 0
    assert json.loads((out / "table2.json").read_text())["modes"] == summary["modes"]
    assert "| Step Sizes | 4 m |" in (out / "table2.md").read_text()
    lines = (out / "table2_trials.jsonl").read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["mode"] == "4"
    assert (out / "trajectories_trial0.png").read_bytes()[:4] == b"\x89PNG"
    assert not (out / "table2_trials.partial.jsonl").exists()  # complete: the final file only


def _fails_on_the_third(task: int) -> dict:
    if task == 2:
        raise KeyboardInterrupt  # Ctrl-C in the middle of a campaign
    return {"trial": task}


def test_an_interrupted_campaign_keeps_the_finished_records(tmp_path):
    import pytest

    from gamma_loc.cli.eval import _saver
    from gamma_loc.eval.campaign import run_tasks

    partial = tmp_path / "table2_trials.partial.jsonl"
    partial.write_text('{"trial": "of an older run"}\n')
    with pytest.raises(KeyboardInterrupt):
        run_tasks(_fails_on_the_third, range(5), 1, progress=False, on_result=_saver(partial))
    got = [json.loads(line) for line in partial.read_text().splitlines()]
    assert got == [{"trial": 0}, {"trial": 1}]


def test_eval_passive_on_a_small_scenario(tmp_path):
    scenario = tmp_path / "mini.yaml"
    scenario.write_text(yaml.safe_dump({
        "bounds": [[0, 0, 0], [5, 4, 2.5]],
        "sources": [{"isotope": "Na-22", "activity_uCi": 61.28, "position": [2.6, 3.2, 0.8]}],
        "background_cps": 5.0,
        "camera_mount": [0, 0, 0.5, 0, 0, 0],
        "passive": {"test": "mini", "path": "Straight", "dwell_s": 60.0,
                    "waypoints": [[1.0, 1.0, 0], [2.5, 1.0, 0], [4.0, 1.0, 0]]},
    }))  # fmt: skip
    out = tmp_path / "t1"
    res = run_cli(["eval", "passive", "--tests", scenario, "--trials", "1", "--jobs", "1",
                   "--out", out, "--json", "--no-progress"], timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    (src,) = summary["tests"]["mini"]["sources"]
    assert src["isotope"] == "Na-22" and {"error_m", "baseline_error_m"} <= set(src)
    assert summary["mean_error_m"] == src["error_m"]
    assert (out / "table1.md").exists() and (out / "table1_mini.png").exists()


def test_bad_input_is_one_line_exit_2(tmp_path):
    cases = [
        (["eval", "active", "--modes", "fast"], "--modes"),
        (["eval", "active", "--trials", "0"], "--trials"),
        (["eval", "active", "--scenario", tmp_path / "none.yaml"], "none.yaml"),
        (["eval", "passive", "--tests", tmp_path / "missing.yaml"], "missing.yaml"),
    ]
    for args, needle in cases:
        res = run_cli([*args, "--out", tmp_path / "o"])
        assert res.returncode == 2, (args, res.stderr)
        assert needle in res.stderr and res.stderr.strip().count("\n") == 0, res.stderr
