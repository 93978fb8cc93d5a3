"""``gamma-loc calibrate --isotope NAME [--isotope NAME ...] [--imaging K=V] [--model K=V]``.

Runs the Monte Carlo calibration of the camera's response for each isotope's window
(:mod:`gamma_loc.calibration.response`, seconds per isotope) and writes it to the disk cache
(``GAMMA_LOC_CACHE_DIR``, default ``~/.cache/gamma_loc``), where the nodes and tools read it
(:func:`gamma_loc.system_model.response.load_response`). ``--isotope all`` calibrates every
known isotope. ``--imaging`` and ``--model`` set imaging-config and model-settings fields that
differ from the defaults (the calibrations for the defaults ship with the package). Prints one
line per isotope, or with ``--json`` one JSON list of the models.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields, replace

from gamma_loc.cli.errors import CliError

HELP = "calibrate the camera's response per isotope on the Monte Carlo camera (disk cache)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--isotope", action="append", default=[], metavar="NAME", help="isotope, or 'all'"
    )
    parser.add_argument(
        "--imaging", action="append", default=[], metavar="KEY=VALUE", help="imaging config"
    )
    parser.add_argument(
        "--model", action="append", default=[], metavar="KEY=VALUE", help="model settings"
    )
    parser.add_argument("--json", action="store_true", help="one JSON list on stdout")


def _value(text: str, default, name: str):
    """``text`` as the type of the field's default value."""
    try:
        if isinstance(default, bool):
            low = text.strip().lower()
            if low not in ("true", "false", "1", "0"):
                raise ValueError
            return low in ("true", "1")
        if isinstance(default, tuple):
            return tuple(float(v) for v in text.split(","))
        return type(default)(text)
    except ValueError:
        kind = type(default).__name__
        raise CliError(f"{name}: expected a {kind} value, got {text!r}") from None


def _with_items(base, items: list[str], option: str):
    """``base`` (a dataclass) with the KEY=VALUE ``items`` of ``option`` set."""
    known = {f.name: getattr(base, f.name) for f in fields(base)}
    changes = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep:
            raise CliError(f"{option} {item!r}: expected KEY=VALUE")
        if key not in known:
            raise CliError(f"{option} {key!r}: unknown; known: {', '.join(known)}")
        changes[key] = _value(text, known[key], f"{option} {key}")
    try:
        return replace(base, **changes)
    except ValueError as err:
        raise CliError(f"{option}: {err}") from None


def _isotopes(names: list[str]) -> list[str]:
    from gamma_loc.physics.isotopes import ISOTOPES
    from gamma_loc.system_model.response import isotope_label

    if not names:
        raise CliError("--isotope NAME is required (or --isotope all)")
    out: list[str] = []
    for name in names:
        if name.strip().lower() == "all":
            out += list(ISOTOPES)
            continue
        try:
            out.append(isotope_label(name))
        except ValueError as err:
            raise CliError(f"--isotope: {err}") from None
    return list(dict.fromkeys(out))


def run(args: argparse.Namespace) -> int:
    from gamma_loc.imaging.config import ImagingConfig
    from gamma_loc.system_model.response import cache_path, calibration_digest
    from gamma_loc.system_model.settings import ModelSettings

    isotopes = _isotopes(args.isotope)
    config = _with_items(ImagingConfig(), args.imaging, "--imaging")
    try:
        config.validate()
    except ValueError as err:
        raise CliError(f"--imaging: {err}") from None
    settings = _with_items(ModelSettings(), args.model, "--model")

    from gamma_loc.calibration.response import calibrate_response

    rows = []
    for iso in isotopes:
        print(f"calibrating {iso} ...", file=sys.stderr)
        model = calibrate_response(iso, config, settings, force=True)
        path = cache_path(calibration_digest(iso, config, settings))
        rows.append({**model.as_dict(), "cache": str(path)})
        if not args.json:
            f = " ".join(f"{v:.4g}" for v in model.area_m2)
            print(
                f"{iso}: f = {f} m^2, kernel capture {model.kernel_capture:.3f}, "
                f"mu_air {model.mu_air_per_m:.4g} /m -> {path}"
            )
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0
