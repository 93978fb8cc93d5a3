"""Side-neighbour pixels at the same depth are one interaction (imaging.neighbours)."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.neighbours import merge_side_neighbours
from gamma_loc.listmode import empty_hits

PITCH = 1.72e-3


def _hits(rows):
    """rows: (event, pixel i, pixel j, z m, energy keV)."""
    h = empty_hits(len(rows))
    for k, (ev, i, j, z, e) in enumerate(rows):
        h[k] = (ev, 0.5 * ev, i * PITCH, j * PITCH, z, e, 0)
    return h


def test_a_chain_of_side_neighbours_merges_diagonals_and_other_depths_do_not():
    hits = _hits(
        [
            (0, 0, 0, 0.0, 100.0), (0, 1, 0, 5e-4, 200.0), (0, 2, 0, 8e-4, 50.0),  # a chain
            (1, 0, 0, 0.0, 300.0), (1, 1, 0, 3e-3, 300.0),  # side neighbours 3 mm apart in z
            (2, 0, 0, 0.0, 10.0), (2, 1, 1, 0.0, 20.0),  # diagonal neighbours
            (3, 0, 0, 0.0, 40.0), (3, 0, 3, 0.0, 60.0), (3, 0, 1, 1e-4, 60.0),  # j 0-1 only
        ]
    )  # fmt: skip
    out, largest = merge_side_neighbours(hits, PITCH, 1e-3)
    assert out["event"].tolist() == [0, 1, 1, 2, 2, 3, 3]
    # event 0: one interaction, energy summed, position energy-weighted, transitively joined
    assert out["energy"][0] == pytest.approx(350.0)
    assert out["x"][0] == pytest.approx(PITCH * (200.0 + 2 * 50.0) / 350.0)
    assert out["z"][0] == pytest.approx((200.0 * 5e-4 + 50.0 * 8e-4) / 350.0)
    assert largest[0] == 1
    # events 1 and 2 untouched; event 3: the pixels j = 0 and 1 merge, j = 3 stays
    np.testing.assert_array_equal(out[1:5], hits[3:7])
    assert sorted(out["energy"][5:].tolist()) == [60.0, 100.0]
    assert hits[largest[5:]]["energy"].tolist() == [60.0, 60.0]
    # energies per event are kept
    np.testing.assert_allclose(
        np.bincount(out["event"], weights=out["energy"]),
        np.bincount(hits["event"], weights=hits["energy"]),
    )


def test_nothing_to_merge_returns_the_input():
    hits = _hits([(0, 0, 0, 0.0, 100.0), (0, 3, 0, 0.0, 200.0), (1, 5, 5, 0.0, 300.0)])
    out, largest = merge_side_neighbours(hits, PITCH, 1e-3)
    assert out is hits
    np.testing.assert_array_equal(largest, np.arange(3))


def test_build_cones_images_a_track_split_over_two_pixels_only_when_merging_is_off():
    # a 662 keV deposit shared by two side-neighbour pixels at the same depth and a real
    # two-site event: merged, the first is a single interaction (counted, not imaged)
    hits = _hits(
        [
            (0, 2, 2, 1e-3, 400.0), (0, 3, 2, 1.2e-3, 261.657),
            (1, 0, 0, -3e-3, 300.0), (1, 4, 4, 2e-3, 361.657),
        ]
    )  # fmt: skip
    hits["x"] -= 2 * PITCH
    hits["y"] -= 2 * PITCH
    on = ImagingConfig()
    off = on.with_(neighbour_merge_dz_m=0.0)
    cones_on, sel_on = build_cones(hits, None, on)
    cones_off, _ = build_cones(hits, None, off)
    assert cones_off.event.tolist() == [0, 1]
    assert cones_on.event.tolist() == [1] and sel_on.singles == 1
    # indices still refer to the caller's hits
    assert {int(cones_on.first_hit[0]), int(cones_on.second_hit[0])} == {2, 3}
