"""The paired Table II study: variant parsing and the paired tables (no missions run)."""

from __future__ import annotations

import math

import pytest

from gamma_loc.eval import active
from gamma_loc.eval.studies import table2_variants as tv


def _rec(mode: str, trial: int, dwell: float, path: float, success: bool = True) -> dict:
    return {"mode": mode, "trial": trial, "success": success, "dwell_min": dwell,
            "distance_m": path, "error_cm": 1.0, "waypoints": 5, "paper_distance_m": path / 2,
            "start_distance_m": 6.0, "stop_reason": "converged" if success else "time_limit",
            "wall_s": 1.0, "cpu_s": 1.0}  # fmt: skip


def test_a_variant_sets_settings_dwell_and_step_fields():
    base = active.ActiveSettings()
    name, s = tv.parse_variant(
        "v:standoff_m=0.5,dwell.min_cones=70,dwell.min_dwell_s=10,adaptive.eta_b=0.05,"
        "alpha_mode=listing",
        base,
    )
    assert name == "v" and s.standoff_m == 0.5 and s.alpha_mode == "listing"
    assert s.dwell.min_cones == 70 and isinstance(s.dwell.min_cones, int)
    assert s.dwell.min_dwell_s == 10.0 and s.adaptive.eta_b == 0.05
    assert s.dwell.max_dwell_s == base.dwell.max_dwell_s  # the rest untouched
    assert tv.parse_variant("plain:", base) == ("plain", base)
    with pytest.raises(ValueError):
        tv.parse_variant("bad:alpha_mode=nonsense", base)


def test_paired_rows_difference_trial_by_trial_over_both_converged():
    records = [_rec("adaptive", i, 2.0 + 0.1 * i, 8.0) for i in range(4)]
    records += [_rec("4", i, 3.0, 20.0 + i) for i in range(3)]
    records.append(_rec("4", 3, 1.0, 1.0, success=False))  # left out: 4 m did not converge
    table = active.paired_markdown(records, ["4", "adaptive"])
    row = next(line for line in table.splitlines() if line.startswith("| 4 m"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # dwell differences -1.0, -0.9, -0.8: mean -0.90, s.e. 0.1 / sqrt(3)
    assert cells[1] == "3" and cells[2] == "3"
    assert cells[3] == f"-0.90 ± {0.1 / math.sqrt(3):.2f}"
    # path differences -12, -13, -14
    assert cells[4] == "3" and cells[5] == f"-13.00 ± {1.0 / math.sqrt(3):.2f}"


def test_the_variant_table_pairs_on_the_trial_index():
    recs = {
        "a": [dict(_rec("adaptive", t, 2.0, 8.0), variant="a") for t in (0, 1, 2)],
        "b": [dict(_rec("adaptive", t, 2.5 + t, 8.0), variant="b") for t in (2, 0, 1)],
    }
    assert tv.paired(recs, "a", "b", "dwell_min") == "+1.50 ± 0.58"
    assert tv.paired(recs, "a", "b", "distance_m") == "+0.00 ± 0.00"
