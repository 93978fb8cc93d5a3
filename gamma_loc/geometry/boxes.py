"""Checks of axis-aligned boxes given as flat parameter lists (the bounds and obstacles of the
mapper and planner parameters): why a list is not a box, or None."""

from __future__ import annotations


def bounds_error(values) -> str | None:
    """Why ``[xmin, ymin, zmin, xmax, ymax, zmax]`` is not a box, or None."""
    if len(values) != 6:
        return "expected 6 values [xmin, ymin, zmin, xmax, ymax, zmax]"
    if not all(values[i + 3] > values[i] for i in range(3)):
        return "each max must exceed its min"
    return None


def boxes_error(values) -> str | None:
    """Why a flat list of boxes (6 values each) is not one, or None."""
    if len(values) % 6:
        return "expected 6 values per box [xmin, ymin, zmin, xmax, ymax, zmax, ...]"
    for k in range(0, len(values), 6):
        if bounds_error(values[k : k + 6]):
            return f"box {k // 6}: each max must exceed its min"
    return None
