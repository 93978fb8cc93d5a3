"""Synthetic list-mode events for the imaging tests."""

from __future__ import annotations

import numpy as np

from gamma_loc.listmode import HIT_DTYPE


def compton_pairs(times: np.ndarray) -> np.ndarray:
    """Two-hit Compton pairs (200 + 461.66 keV = the Cs-137 line) at ``times``."""
    hits = np.zeros(2 * times.size, HIT_DTYPE)
    hits["event"] = np.repeat(np.arange(times.size), 2)
    hits["t"] = np.repeat(times, 2)
    hits["energy"] = np.tile([200.0, 461.66], times.size)
    hits["x"] = np.tile([0.001, -0.004], times.size)
    return hits
