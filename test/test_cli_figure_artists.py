"""What the figures draw (issue 17): the truth on ``image``'s sky PNG and on ``map.png``, and
every sky label on the plot, read back from the matplotlib figures the commands save."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from gamma_loc.imaging.peaks import Peak

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")


@pytest.fixture
def saved(monkeypatch):
    """The figures the code saves, drawn (so text extents are known) before they are closed."""
    from matplotlib.figure import Figure

    figures: list = []
    original = Figure.savefig

    def keep(self, *args, **kwargs):
        original(self, *args, **kwargs)
        self.saved_renderer = self.canvas.get_renderer()  # plt.close swaps the canvas later
        figures.append(self)

    monkeypatch.setattr(Figure, "savefig", keep)
    return figures


def _inside(fig, ax, text) -> bool:
    """The text lies on the plot (the sky's axes), not over its edge."""
    renderer = fig.saved_renderer
    box, frame = text.get_window_extent(renderer), ax.get_window_extent(renderer)
    return box.x0 >= frame.x0 and box.y0 >= frame.y0 and box.x1 <= frame.x1 and box.y1 <= frame.y1


def _peak(az: float, el: float, fraction: float) -> Peak:
    return Peak(np.array([1.0, 0.0, 0.0]), az, el, fraction, 1.0)


def test_sky_png_marks_the_truth_and_keeps_every_label_inside(saved, tmp_path):
    from gamma_loc.cli.image import draw_png

    # peaks and truths in the corners, where a label on a fixed side leaves the plot
    peaks = [_peak(178.0, 88.0, 0.5), _peak(-178.0, -88.0, 0.3), _peak(0.0, 0.0, 0.2)]
    result = SimpleNamespace(density=np.ones((90, 180)), peaks=peaks, cones=10)
    truths = [("Cs-137", 179.0, -89.0), ("Co-60", -179.0, 89.0), ("Am-241", 0.0, 0.0)]
    draw_png(result, tmp_path / "sky.png", "sky", truths)
    (fig,) = saved
    texts = {t.get_text(): t for t in fig.axes[0].texts}
    assert {"Cs-137 truth", "Co-60 truth", "Am-241 truth"} <= set(texts), list(texts)
    assert {"1: 50%", "2: 30%", "3: 20%"} <= set(texts), list(texts)
    for label, text in texts.items():
        assert _inside(fig, fig.axes[0], text), label


def test_map_png_marks_the_truth_inside_the_mapped_box(saved, tmp_path):
    from gamma_loc.mapping.export import write_png
    from gamma_loc.mapping.occupancy.radiation_map import RadiationMap

    bounds = np.array([[0.0, 0.0, 0.0], [5.0, 4.0, 3.0]])
    rmap = RadiationMap(bounds, 0.5)
    truth = [("Cs-137", np.array([2.6, 2.2, 0.8]))]
    write_png(rmap, tmp_path / "map.png", [], truth=truth, limits=(bounds[0], bounds[1]))
    (fig,) = saved
    top, side = fig.axes[:2]
    for ax, (a, b) in ((top, (0, 1)), (side, (0, 2))):
        marks = [ln for ln in ax.get_lines() if ln.get_label() == "Cs-137 truth"]
        assert marks, [ln.get_label() for ln in ax.get_lines()]
        assert marks[0].get_xydata()[0] == pytest.approx([truth[0][1][a], truth[0][1][b]])
        assert ax.get_ylim()[0] >= 0.0  # never below the floor
