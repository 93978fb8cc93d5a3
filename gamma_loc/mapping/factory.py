"""``make_mapper(mode, settings)``: the mapper core of a mode, from settings or parameters."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from gamma_loc.mapping.mlem3d.online import OnlineMapper3D, OnlineSettings
from gamma_loc.mapping.occupancy.core import OccupancyMapper, OccupancySettings
from gamma_loc.mapping.protocol import MapperCore

MODES = ("occupancy", "mlem3d")

_CORES = {
    "occupancy": (OccupancyMapper, OccupancySettings),
    "mlem3d": (OnlineMapper3D, OnlineSettings),
}


def _entry(mode: str):
    if mode not in _CORES:
        raise ValueError(f"mapper mode must be one of {', '.join(MODES)}, got {mode!r}")
    return _CORES[mode]


def mapper_settings(mode: str, params: Mapping[str, Any]) -> OccupancySettings | OnlineSettings:
    """A mode's settings from the ``radiation_mapper`` parameter values (a plain dict)."""
    return _entry(mode)[1].from_params(params)


def make_mapper(
    mode: str, settings: OccupancySettings | OnlineSettings | Mapping[str, Any] | None = None
) -> MapperCore:
    """The core of ``mode`` ('occupancy' | 'mlem3d'); ``settings``: the mode's settings, the
    node's parameter values, or None for the defaults."""
    core_type, settings_type = _entry(mode)
    if isinstance(settings, Mapping):
        settings = settings_type.from_params(settings)
    if settings is not None and not isinstance(settings, settings_type):
        raise TypeError(
            f"mode {mode!r} takes {settings_type.__name__}, got {type(settings).__name__}"
        )
    return core_type(settings)
