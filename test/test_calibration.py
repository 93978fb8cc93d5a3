"""The response calibration as its own stage: the pipeline reads, only calibration computes.

Checks that can fail: load_response finds the shipped calibration of every isotope without
running the Monte Carlo (the MC is made to raise; a fresh process does not even import the
simulator); the disk cache comes first; an uncalibrated config raises a ValueError naming the
isotope and the command; the shipped data are what the procedure computes today; ``gamma-loc
calibrate`` writes what load_response then reads, and refuses bad input in one line.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from ros_harness import run_cli

from gamma_loc.calibration import response as calibration
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.physics.isotopes import ISOTOPES
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.system_model import response
from gamma_loc.system_model.response import NotCalibratedError, load_response
from gamma_loc.system_model.settings import ModelSettings


@pytest.fixture(autouse=True)
def _empty_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GAMMA_LOC_CACHE_DIR", str(tmp_path / "cache"))


def _no_mc(monkeypatch):
    def refuse(*_args, **_kwargs):
        raise AssertionError("the Monte Carlo ran")

    monkeypatch.setattr(CameraSimulator, "simulate", refuse)
    monkeypatch.setattr(calibration, "run_calibration", refuse)


def test_load_response_reads_every_shipped_isotope_without_the_monte_carlo(monkeypatch):
    _no_mc(monkeypatch)
    for name in ISOTOPES:
        model = load_response(name)
        assert model.label == name
        assert len(model.area_m2) == 4 and model.line_kev > 0
    # any spelling of the isotope, and the calibration entry returns the same stored model
    assert load_response("cs137") == load_response("Cs-137")
    assert calibration.calibrate_response("Cs-137") == load_response("Cs-137")


def test_a_fresh_process_reads_the_response_without_importing_the_simulator(tmp_path):
    code = (
        "import sys; from gamma_loc.system_model.response import load_response; "
        "load_response('Co-60'); "
        "print(sorted(m for m in sys.modules if m.startswith(('gamma_loc.sim', "
        "'gamma_loc.calibration'))))"
    )
    env_cache = {"GAMMA_LOC_CACHE_DIR": str(tmp_path / "cache")}
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, **env_cache},
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]", res.stdout


def test_the_disk_cache_comes_before_the_shipped_data(monkeypatch):
    _no_mc(monkeypatch)
    shipped = load_response("Na-22")
    digest = response.calibration_digest("Na-22", ImagingConfig(), ModelSettings())
    path = response.cache_path(digest)
    path.parent.mkdir(parents=True)
    mine = {**shipped.as_dict(), "kernel_capture": 0.5}
    path.write_text(json.dumps(mine))
    assert load_response("Na-22").kernel_capture == 0.5
    path.write_text("{not json")  # a broken cache entry falls back to the shipped one
    assert load_response("Na-22") == shipped


def test_an_uncalibrated_config_raises_naming_the_isotope_and_the_command(monkeypatch):
    _no_mc(monkeypatch)
    config = ImagingConfig(window_fwhm=2.0)
    with pytest.raises(NotCalibratedError) as info:
        load_response("Co-60", config, ModelSettings(sigma_scale=1.3))
    assert isinstance(info.value, ValueError)
    text = str(info.value)
    assert "Co-60" in text
    cmd = "gamma-loc calibrate --isotope Co-60 --imaging window_fwhm=2.0 --model sigma_scale=1.3"
    assert cmd in text
    with pytest.raises(ValueError, match="unknown isotope"):
        load_response("Xx-999")


def test_the_shipped_data_cover_every_isotope_for_the_defaults():
    shipped = response.shipped_responses()
    for name in ISOTOPES:
        digest = response.calibration_digest(name, ImagingConfig(), ModelSettings())
        assert digest in shipped, f"{name}: run python -m gamma_loc.calibration.shipped"
        assert shipped[digest].label == name


def _same(a, b) -> None:
    assert a.label == b.label
    np.testing.assert_allclose(a.area_m2, b.area_m2, rtol=1e-9, atol=1e-15)
    for name in ("mu_air_per_m", "line_kev", "kernel_capture"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-9)


@pytest.mark.timeout(900)  # a Monte Carlo run on a cold numba cache, loaded machine
def test_the_shipped_calibration_is_what_the_procedure_computes():
    """Cs-137 recomputed (a few seconds): the shipped data are not stale."""
    _same(calibration.run_calibration("Cs-137"), load_response("Cs-137"))


@pytest.mark.long
def test_every_shipped_calibration_is_what_the_procedure_computes():
    for name in ISOTOPES:
        _same(calibration.run_calibration(name), load_response(name))


@pytest.mark.timeout(900)  # a Monte Carlo run on a cold numba cache, loaded machine
def test_calibrate_command_writes_what_load_response_reads(tmp_path):
    cache = tmp_path / "cli_cache"
    res = run_cli(
        ["calibrate", "--isotope", "Co-60", "--imaging", "window_fwhm=2", "--json"],
        timeout=600,
        env={"GAMMA_LOC_CACHE_DIR": str(cache)},
    )
    assert res.returncode == 0, res.stderr
    rows = json.loads(res.stdout)
    assert [r["label"] for r in rows] == ["Co-60"]
    config = ImagingConfig(window_fwhm=2.0)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GAMMA_LOC_CACHE_DIR", str(cache))
        got = load_response("Co-60", config)
    assert list(got.area_m2) == rows[0]["area_m2"]
    assert got != load_response("Co-60")  # a wider window: another calibration


@pytest.mark.parametrize(
    ("args", "text"),
    [
        ([], "--isotope NAME is required"),
        (["--isotope", "Xx-999"], "unknown isotope 'Xx-999'"),
        (["--isotope", "Cs-137", "--imaging", "nope=1"], "--imaging 'nope': unknown"),
        (["--isotope", "Cs-137", "--imaging", "window_fwhm=99"], "window_fwhm"),
        (["--isotope", "Cs-137", "--model", "tail_weight=x"], "expected a float"),
        (["--isotope", "Cs-137", "--model", "klein_nishina"], "expected KEY=VALUE"),
    ],
)
def test_calibrate_refuses_bad_input_in_one_line(args, text, tmp_path):
    res = run_cli(["calibrate", *args], timeout=120, env={"GAMMA_LOC_CACHE_DIR": str(tmp_path)})
    assert res.returncode == 2, res.stderr
    assert text in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
