"""The calibrations shipped with the package: every isotope of :mod:`gamma_loc.physics.isotopes`
with the default imaging config and model settings, so that a node or a tool never has to run
the Monte Carlo. Regenerate after a change of the camera simulation, the imaging defaults, the
model defaults or the calibration procedure (test_calibration checks they still agree):

    python -m gamma_loc.calibration.shipped [--jobs N]
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

from gamma_loc.atomic_write import atomic_write_text
from gamma_loc.calibration.response import run_calibration
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.physics.isotopes import ISOTOPES
from gamma_loc.system_model.response import (
    CALIBRATION_VERSION,
    SHIPPED_RESPONSES,
    ResponseModel,
    calibration_digest,
)
from gamma_loc.system_model.settings import ModelSettings


def shipped_document(models: dict[str, ResponseModel]) -> dict:
    """The package-data document for calibrations (isotope -> model) of the default config."""
    config, settings = ImagingConfig(), ModelSettings()
    return {
        "version": CALIBRATION_VERSION,
        "about": "gamma_loc.calibration.run_calibration for the default imaging config and "
        "model settings below; regenerate: python -m gamma_loc.calibration.shipped",
        "imaging": config.as_dict(),
        "model": asdict(settings),
        "responses": {
            calibration_digest(iso, config, settings): models[iso].as_dict() for iso in models
        },
    }


def write_shipped(path: Path = SHIPPED_RESPONSES, jobs: int = 1) -> dict[str, ResponseModel]:
    """Calibrate every isotope (default config and settings) and write ``path``."""
    names = list(ISOTOPES)
    if jobs <= 1:
        models = {name: run_calibration(name) for name in names}
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            models = dict(zip(names, pool.map(run_calibration, names), strict=True))
    atomic_write_text(path, json.dumps(shipped_document(models), indent=1) + "\n")
    return models


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gamma_loc.calibration.shipped")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--out", type=Path, default=SHIPPED_RESPONSES, help="file to write")
    args = parser.parse_args(argv)
    models = write_shipped(args.out, args.jobs)
    for iso, m in models.items():
        print(f"{iso}: f = {list(m.area_m2)}, kernel capture {m.kernel_capture:.4f}")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
