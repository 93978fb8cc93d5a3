"""Calibration: the procedures that measure the system model's constants on the Monte Carlo
camera and store them (a layer above estimation: it simulates, images and fits).

- :mod:`response`: the camera's absolute response per isotope window
  (:class:`gamma_loc.system_model.response.ResponseModel`): :func:`run_calibration` runs the
  Monte Carlo, :func:`calibrate_response` returns a stored calibration or runs it and writes the
  disk cache; ``gamma-loc calibrate`` on the command line.
- :mod:`shipped`: regenerates the calibrations shipped with the package
  (``gamma_loc/system_model/responses.json``: every isotope, default imaging config and model
  settings), ``python -m gamma_loc.calibration.shipped``.

The pipeline never calibrates: it reads with :func:`gamma_loc.system_model.response.load_response`
(system model, sensitivity and reconstruction kept apart, as MEGAlib and CORESI do).
"""

from gamma_loc.calibration.response import calibrate_response, run_calibration

__all__ = ["calibrate_response", "run_calibration"]
