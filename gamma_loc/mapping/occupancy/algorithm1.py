"""Eq. 2 and the weights of Algorithm 1 (paper section II-A.3), as small pure functions.

Algorithm 1 for dwell t, with counts = length(z_t), dwell times T_1..T_t and a map threshold:
positive voxels (p_j >= threshold) move towards p_j by alpha_c, negative ones by alpha_t,
m_j <- m_j + alpha (p_j - m_j). ``T_t`` is the cumulative measurement time at the end of dwell t
(the sum of dwell durations: "negative measurements are scaled by the duration of z(t)"), so
T_t - T_{t-1} = d_t, this dwell's duration. Three readings of the weights (``mode``):

``"moving_average"``: the update the paper says Algorithm 1 "simplifies to", a running
    mean in which every dwell keeps its weight: alpha_c = c_t / sum_{k<=t} c_k and
    alpha_t = d_t / sum_{k<=t} d_k = (T_t - T_{t-1}) / (T_t - T_0). The map is then the counts-
    (positives) or time- (negatives) weighted mean of the dwells' p.
``"listing"``: the index bounds exactly as printed in the listing: total counts =
    sum_{k=1}^{t-1} c_k, alpha_c = c_t / total counts, alpha_t = (T_t - T_{t-1}) / (T_t - T_1).
    Both sums skip one dwell, so alpha = 1 at t = 2 (the second dwell overwrites the first) and
    alpha_c > 1 whenever a dwell has more counts than all earlier ones together.
``"counts"`` (default, chosen on paired active and passive runs, docs/mapping.md): the moving
    average with the absence term weighted by counts as well as the
    presence term, alpha_c = alpha_t = c_t / sum_{k<=t} c_k: the map is the counts-weighted mean
    of the dwells' p. With the dwell-until-N-cones policy the near dwells are short but carry as
    many photons as the far ones, so they erase the far dwells' wide blob at the same rate as
    they add their own peak (under ``moving_average`` a 10 s near dwell moves m by 10/T_t only).
    A dwell without counts then changes nothing (it carries no photon, so no evidence either way).

Decisions the paper leaves open (DESIGN.md section 7; docs/mapping.md has the measured effect):

* t = 1: the listing's weights are 0/0; the first dwell initialises the map, m = p^(1) (the
  moving average gives alpha = 1 at t = 1 anyway).
* Every weight is clipped to [0, 1] so that m stays a probability (alpha = 1: "replace by this
  dwell's p"); 0/0 with a non-zero numerator (all earlier dwells had no counts) gives 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ALPHA_MODES = ("moving_average", "listing", "counts")
DEFAULT_ALPHA_MODE = "moving_average"  # docs/mapping.md: chosen on paired active and passive runs


@dataclass(frozen=True)
class Weights:
    alpha_c: float  # positive-measurement weight
    alpha_t: float  # negative-measurement weight


def _share(numerator: float, denominator: float) -> float:
    if numerator <= 0.0:
        return 0.0
    if denominator <= 0.0:
        return 1.0
    return min(1.0, numerator / denominator)


def algorithm1_weights(
    counts: int,
    duration: float,
    prior_counts: int,
    prior_time: float,
    first_duration: float,
    mode: str = DEFAULT_ALPHA_MODE,
) -> Weights:
    """alpha_c, alpha_t of Algorithm 1 for a dwell t >= 2.

    counts, duration: of this dwell. prior_counts: sum of the counts of dwells 1..t-1.
    prior_time: T_{t-1} (sum of the durations of dwells 1..t-1). first_duration: T_1.
    """
    if mode == "moving_average":
        return Weights(
            alpha_c=_share(float(counts), float(prior_counts + counts)),
            alpha_t=_share(duration, prior_time + duration),
        )
    if mode == "listing":
        return Weights(
            alpha_c=_share(float(counts), float(prior_counts)),
            alpha_t=_share(duration, prior_time + duration - first_duration),
        )
    if mode == "counts":
        share = _share(float(counts), float(prior_counts + counts))
        return Weights(alpha_c=share, alpha_t=share)
    raise ValueError(f"alpha_mode must be one of {ALPHA_MODES}, got {mode!r}")


def occupancy_image(image: np.ndarray, counts: int) -> np.ndarray:
    """Eq. 2 on the sky image: p = lambda / max(lambda); all zeros if the dwell had no counts.

    The image pixel's p is what every voxel along that pixel's direction receives (the paper:
    "each voxel is updated with the occupancy probability of the corresponding 2D image pixel"),
    so the maximum is taken over the image, before projection. An image with no positive pixel
    also gives p = 0 (there is nothing to normalise). Negative pixels (rounding) are clipped.
    """
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2 or img.shape[0] < 2 or img.shape[1] < 2:
        raise ValueError(f"sky image must be 2-D with at least 2x2 pixels, got shape {img.shape}")
    if not np.all(np.isfinite(img)):
        raise ValueError("sky image holds NaN or infinite values")
    peak = float(img.max())
    if counts <= 0 or peak <= 0.0:
        return np.zeros_like(img)
    return np.ascontiguousarray(np.clip(img / np.float32(peak), 0.0, 1.0), dtype=np.float32)
