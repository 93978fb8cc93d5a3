"""The camera's effective area for imaged events, the one formula (numba and numpy).

For a unit vector w in the camera frame (from the camera to the source):

    A(w) = f0 + f1 |w_z| + f2 w_z^2 + f3 |w_x w_y|      (m^2 per decay, all lines in the window)

:func:`area_terms` holds the regressors (1, |w_z|, w_z^2, |w_x w_y|) and :func:`area_slope` their
derivative; the numba kernels of :mod:`gamma_loc.system_model.near_field` and the 3D MLEM reach
them through :func:`camera_area`, the calibration's least squares and
:meth:`gamma_loc.system_model.response.ResponseModel.effective_area` through
:func:`area_design`. Why this form: see :mod:`gamma_loc.system_model.response`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

MIN_AREA_M2 = 1e-12  # the area never drops to zero (a source is always seen a little)


@njit(cache=True, fastmath=True)
def area_terms(wx, wy, wz):
    """The regressors (1, |w_z|, w_z^2, |w_x w_y|) of the area model at camera-frame w."""
    awz = abs(wz)
    return 1.0, awz, wz * wz, abs(wx * wy)


@njit(cache=True, fastmath=True)
def area_slope(f, wx, wy, wz):
    """dA/dw (camera frame) for the coefficients ``f``."""
    sx = f[3] * abs(wy) * (1.0 if wx >= 0 else -1.0)
    sy = f[3] * abs(wx) * (1.0 if wy >= 0 else -1.0)
    sz = f[1] * (1.0 if wz >= 0 else -1.0) + 2.0 * f[2] * wz
    return sx, sy, sz


@njit(cache=True, fastmath=True)
def camera_area(rot, ux, uy, uz, f):
    """(A(w), wx, wy, wz) for the map-frame unit vector u seen by a camera of rotation ``rot``
    (camera -> map): w = rot^T u."""
    wx = rot[0, 0] * ux + rot[1, 0] * uy + rot[2, 0] * uz
    wy = rot[0, 1] * ux + rot[1, 1] * uy + rot[2, 1] * uz
    wz = rot[0, 2] * ux + rot[1, 2] * uy + rot[2, 2] * uz
    t0, t1, t2, t3 = area_terms(wx, wy, wz)
    area = max(f[0] * t0 + f[1] * t1 + f[2] * t2 + f[3] * t3, MIN_AREA_M2)
    return area, wx, wy, wz


@njit(cache=True)
def _design_rows(w, out):
    for k in range(w.shape[0]):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = area_terms(w[k, 0], w[k, 1], w[k, 2])


def area_design(w_cam: np.ndarray) -> np.ndarray:
    """(..., 4) regressors of the area model for camera-frame unit vectors (..., 3)."""
    w = np.asarray(w_cam, dtype=np.float64)
    flat = np.ascontiguousarray(w.reshape(-1, 3))
    out = np.empty((len(flat), 4))
    _design_rows(flat, out)
    return out.reshape((*w.shape[:-1], 4))


def effective_area(w_cam: np.ndarray, f: np.ndarray) -> np.ndarray:
    """A(w) in m^2 for camera-frame unit vectors (..., 3) and coefficients ``f`` (4,)."""
    return np.maximum(area_design(w_cam) @ np.asarray(f, dtype=np.float64), MIN_AREA_M2)
