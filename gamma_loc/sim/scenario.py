"""Scenario files: the world (sources, obstacles, background) plus the robot's start, in YAML.

Accepted form (units: metres, seconds, keV, counts/s; DESIGN.md section 6, plus optional keys)::

    name: cs137_room                 # optional, default: the file name
    description: free text           # optional
    date: 2025-06-01                 # optional: decay-correct sources that have reference_date
    bounds: [[0.0, 0.0, 0.0], [5.0, 4.0, 3.0]]
    sources:
      - {isotope: Cs-137, activity_uCi: 100.0, position: [2.5, 2.0, 1.0]}
      - {isotope: Co-60, activity_Bq: 1.8e6, position: [1.0, 3.0, 0.5],
         reference_date: 2020-01-01, name: co_check, xrays: true}
    obstacles:                       # optional, axis-aligned boxes
      - {min: [3.0, 3.0, 0.0], max: [3.1, 3.5, 0.3], material: lead}
    background_cps: 5.0              # optional: recorded background events per second
    background_spectrum: natural     # optional: 'natural' or {continuum_weight, continuum_index,
                                     #   e_min_keV, e_max_keV, lines: [[keV, weight], ...]}
    robot: {start: [1.0, 1.0, 1.0], speed: 0.5, planar: false}   # optional
    camera_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]                  # optional, base_link -> camera
    extra: {...}                     # optional, free-form, for other tools (kept, not checked)
    passive: {...}                   # optional, Table I campaign block (kept in extra['passive'])
    active: {...}                    # optional, Table II campaign block (kept in extra['active'])

Activity: exactly one of activity_uCi, activity_mCi, activity_Bq, activity_kBq, activity_MBq.
Every problem raises :class:`ScenarioError` with the message ``"<file>: <key>: <reason>"``.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gamma_loc.physics.isotopes import decay_corrected_activity, get_isotope, to_becquerel
from gamma_loc.physics.materials import get_material
from gamma_loc.sim.world import BackgroundSpectrum, Box, PointSource, World

TOP_KEYS = (
    "name",
    "description",
    "date",
    "bounds",
    "sources",
    "obstacles",
    "background_cps",
    "background_spectrum",
    "robot",
    "camera_mount",
    "extra",
    *("passive", "active"),  # blocks of the evaluation campaigns: kept in extra, not checked here
)
FREE_BLOCKS = ("extra", "passive", "active")
ACTIVITY_KEYS = {
    "activity_uCi": "uCi",
    "activity_mCi": "mCi",
    "activity_Bq": "Bq",
    "activity_kBq": "kBq",
    "activity_MBq": "MBq",
}
SOURCE_KEYS = ("isotope", "position", "reference_date", "name", "xrays", *ACTIVITY_KEYS)
OBSTACLE_KEYS = ("min", "max", "material", "name")
ROBOT_KEYS = ("start", "speed", "planar")
SPECTRUM_KEYS = ("continuum_weight", "continuum_index", "e_min_keV", "e_max_keV", "lines")


def _printable(text: str) -> str:
    """``text`` with control characters (newlines, tabs, ...) escaped as in a Python literal."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class ScenarioError(ValueError):
    """A scenario file that cannot be used; message ``"<file>: <key>: <reason>"``."""

    def __init__(self, path: object, key: str, reason: str) -> None:
        # One line whatever the file holds: a key may contain a newline (found by fuzzing)
        super().__init__(": ".join(_printable(str(x)) for x in (path, key, reason)))
        self.path = str(path)
        self.key = key
        self.reason = reason


@dataclass
class RobotConfig:
    start: np.ndarray
    speed: float = 0.5  # m/s
    planar: bool = False  # True: the robot stays at its start height (ground robot)


@dataclass
class Scenario:
    """A loaded scenario. ``bounds`` is (2, 3): min corner, max corner (map frame, m)."""

    name: str
    path: str
    bounds: np.ndarray
    sources: list[PointSource]
    obstacles: list[Box] = field(default_factory=list)
    background_cps: float = 0.0
    background_spectrum: BackgroundSpectrum = field(default_factory=BackgroundSpectrum)
    robot: RobotConfig | None = None
    camera_mount: np.ndarray = field(default_factory=lambda: np.zeros(6))
    description: str = ""
    source_names: list[str] = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    def world(self) -> World:
        """The simulation world of this scenario (a fresh object each call)."""
        return World(
            sources=list(self.sources),
            obstacles=list(self.obstacles),
            background_cps=self.background_cps,
            background_spectrum=self.background_spectrum,
        )

    def contains(self, point) -> bool:
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= self.bounds[0]) and np.all(p <= self.bounds[1]))


# --- YAML with duplicate-key detection ---------------------------------------------------


class _UniqueKeyLoader(yaml.SafeLoader):
    pass


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen: set = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:  # e.g. '- {isotope: Cs-137, ...}:' -- a mapping used as a key
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark, "found unhashable key",
                key_node.start_mark,
            ) from None  # fmt: skip
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping
)


# --- validation helpers -------------------------------------------------------------------


class _Checker:
    def __init__(self, path: object) -> None:
        self.path = path

    def fail(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(self.path, key, reason)

    def mapping(self, value: Any, key: str, allowed: tuple[str, ...]) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, f"expected a mapping, got {_kind(value)}")
        unknown = [k for k in value if k not in allowed]
        if unknown:
            where = f"{key}.{unknown[0]}" if key else str(unknown[0])
            raise self.fail(where, f"unknown key; allowed: {', '.join(allowed)}")
        return value

    def number(self, value: Any, key: str, lo: float | None = None, lo_open=False) -> float:
        if isinstance(value, bool) or value is None:
            raise self.fail(key, f"expected a number, got {_kind(value)}")
        try:
            x = float(value)  # PyYAML reads '1e3' (no dot) as a string: accept it
        except (TypeError, ValueError):
            raise self.fail(key, f"expected a number, got {value!r}") from None
        if not math.isfinite(x):
            raise self.fail(key, f"must be finite, got {value!r}")
        if lo is not None and (x <= lo if lo_open else x < lo):
            raise self.fail(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {x:g}")
        return x

    def vector(self, value: Any, key: str, length: int | tuple[int, ...]) -> np.ndarray:
        lengths = (length,) if isinstance(length, int) else length
        if not isinstance(value, list | tuple):
            raise self.fail(key, f"expected a list of {_or(lengths)} numbers, got {_kind(value)}")
        if len(value) not in lengths:
            raise self.fail(key, f"expected {_or(lengths)} numbers, got {len(value)}")
        return np.array([self.number(v, f"{key}[{i}]") for i, v in enumerate(value)])

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {value!r}")
        return value

    def date(self, value: Any, key: str) -> _dt.date:
        if isinstance(value, _dt.date):
            return value
        if isinstance(value, str):
            try:
                return _dt.datetime.fromisoformat(value)
            except ValueError:
                pass
        raise self.fail(key, f"expected an ISO date (YYYY-MM-DD), got {value!r}")


def _kind(value: Any) -> str:
    return "nothing" if value is None else type(value).__name__


def _or(lengths: tuple[int, ...]) -> str:
    return " or ".join(str(n) for n in lengths)


# --- loading ---------------------------------------------------------------------------------


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(p, "file", "no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(p, "file", f"cannot read: {err}") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "yaml"
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ScenarioError(p, where, f"invalid YAML: {problem}") from None
    return parse_scenario(data, p)


def parse_scenario(data: Any, path: str | Path = "<scenario>") -> Scenario:
    """Validate an already-parsed scenario mapping (see the module docstring for the form).

    The sections are checked in file order (bounds first: positions are checked against them),
    so the first problem reported is the same whatever else is wrong."""
    c = _Checker(path)
    if data is None:
        raise c.fail("file", "empty scenario")
    c.mapping(data, "", TOP_KEYS)
    for required in ("bounds", "sources"):
        if required not in data:
            raise c.fail(required, "missing (required)")
    bounds = _bounds(c, data["bounds"])
    date = c.date(data["date"], "date") if data.get("date") is not None else None
    sources, names = _sources(c, data["sources"], bounds, date)
    obstacles = _obstacles(c, data.get("obstacles") or [], bounds)
    background = 0.0
    if data.get("background_cps") is not None:
        background = c.number(data["background_cps"], "background_cps", lo=0.0)
    spectrum = _spectrum(c, data.get("background_spectrum"))
    robot = _robot(c, data["robot"], bounds) if data.get("robot") is not None else None
    mount = np.zeros(6)
    if data.get("camera_mount") is not None:
        m = c.vector(data["camera_mount"], "camera_mount", (3, 6))
        mount[: m.size] = m
    extra = _extra(c, data)
    name = data.get("name")
    if name is not None and not isinstance(name, str):
        raise c.fail("name", f"expected a string, got {_kind(name)}")
    return Scenario(
        name=name or Path(str(path)).stem,
        path=str(path),
        bounds=bounds,
        sources=sources,
        obstacles=obstacles,
        background_cps=background,
        background_spectrum=spectrum,
        robot=robot,
        camera_mount=mount,
        description=str(data.get("description") or ""),
        source_names=names,
        extra=extra,
    )


def _inside(p: np.ndarray, bounds: np.ndarray) -> bool:
    return bool(np.all(p >= bounds[0]) and np.all(p <= bounds[1]))


def _bounds(c: _Checker, raw: Any) -> np.ndarray:
    if not isinstance(raw, list | tuple) or len(raw) != 2:
        raise c.fail("bounds", "expected [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
    bounds = np.stack([c.vector(b, f"bounds[{i}]", 3) for i, b in enumerate(raw)])
    for a, axis in enumerate("xyz"):
        if not bounds[0, a] < bounds[1, a]:
            raise c.fail("bounds", f"min {axis} ({bounds[0, a]:g}) must be < max {axis}")
    return bounds


def _sources(
    c: _Checker, raw: Any, bounds: np.ndarray, date: _dt.date | None
) -> tuple[list[PointSource], list[str]]:
    if not isinstance(raw, list):
        raise c.fail("sources", f"expected a list of sources, got {_kind(raw)}")
    sources: list[PointSource] = []
    names: list[str] = []
    for i, s in enumerate(raw):
        source = _source(c, s, f"sources[{i}]", bounds, date)
        sources.append(source)
        names.append(str(s.get("name", f"{source.isotope.name}#{i}")))
    return sources, names


def _source(
    c: _Checker, s: Any, key: str, bounds: np.ndarray, date: _dt.date | None
) -> PointSource:
    c.mapping(s, key, SOURCE_KEYS)
    if "isotope" not in s:
        raise c.fail(f"{key}.isotope", "missing (required)")
    try:
        isotope = get_isotope(s["isotope"])
    except KeyError as err:
        raise c.fail(f"{key}.isotope", err.args[0]) from None
    given = [k for k in ACTIVITY_KEYS if k in s]
    if len(given) != 1:
        stray = [k for k in s if k.lower().startswith("activity")]
        reason = (
            f"give exactly one of {', '.join(ACTIVITY_KEYS)}"
            if not stray or len(given) > 1
            else f"unknown activity unit {stray[0]!r}; use one of {', '.join(ACTIVITY_KEYS)}"
        )
        raise c.fail(f"{key}.activity", reason)
    akey = given[0]
    value = c.number(s[akey], f"{key}.{akey}", lo=0.0, lo_open=True)
    activity = to_becquerel(value, ACTIVITY_KEYS[akey])
    if "position" not in s:
        raise c.fail(f"{key}.position", "missing (required)")
    position = c.vector(s["position"], f"{key}.position", 3)
    if not _inside(position, bounds):
        raise c.fail(
            f"{key}.position",
            f"{position.tolist()} is outside bounds {bounds.tolist()}",
        )
    if s.get("reference_date") is not None:
        ref = c.date(s["reference_date"], f"{key}.reference_date")
        if date is None:
            raise c.fail(f"{key}.reference_date", "needs a top-level 'date' to decay to")
        activity = decay_corrected_activity(isotope, activity, ref, date)
    if not (math.isfinite(activity) and activity > 0):  # e.g. 1e308 uCi overflows in Bq
        when = " at 'date'" if s.get("reference_date") is not None else ""
        reason = f"{value:g} {ACTIVITY_KEYS[akey]} is {activity:g} Bq{when}; out of range"
        raise c.fail(f"{key}.{akey}", reason)
    xrays = c.boolean(s["xrays"], f"{key}.xrays") if "xrays" in s else True
    return PointSource(isotope, activity, position, include_xrays=xrays)


def _obstacles(c: _Checker, raw: Any, bounds: np.ndarray) -> list[Box]:
    if not isinstance(raw, list):
        raise c.fail("obstacles", f"expected a list of boxes, got {_kind(raw)}")
    obstacles: list[Box] = []
    for i, o in enumerate(raw):
        key = f"obstacles[{i}]"
        c.mapping(o, key, OBSTACLE_KEYS)
        for required in ("min", "max", "material"):
            if required not in o:
                raise c.fail(f"{key}.{required}", "missing (required)")
        lo = c.vector(o["min"], f"{key}.min", 3)
        hi = c.vector(o["max"], f"{key}.max", 3)
        for a, axis in enumerate("xyz"):
            if not lo[a] < hi[a]:
                raise c.fail(
                    f"{key}.min", f"min {axis} ({lo[a]:g}) must be < max {axis} ({hi[a]:g})"
                )
        if np.any(hi < bounds[0]) or np.any(lo > bounds[1]):
            raise c.fail(key, "box lies entirely outside bounds")
        try:
            material = get_material(o["material"])
        except KeyError as err:
            raise c.fail(f"{key}.material", err.args[0]) from None
        obstacles.append(Box(lo, hi, material))
    return obstacles


def _robot(c: _Checker, raw: Any, bounds: np.ndarray) -> RobotConfig:
    r = c.mapping(raw, "robot", ROBOT_KEYS)
    if "start" not in r:
        raise c.fail("robot.start", "missing (required)")
    start = c.vector(r["start"], "robot.start", 3)
    if not _inside(start, bounds):
        raise c.fail("robot.start", f"{start.tolist()} is outside bounds {bounds.tolist()}")
    speed = c.number(r.get("speed", 0.5), "robot.speed", lo=0.0, lo_open=True)
    planar = c.boolean(r.get("planar", False), "robot.planar")
    return RobotConfig(start, speed, planar)


def _extra(c: _Checker, data: dict) -> dict:
    """``extra`` plus the campaign blocks (``passive``, ``active``) kept in it unchecked."""
    extra = dict(data.get("extra") or {}) if isinstance(data.get("extra") or {}, dict) else None
    if extra is None:
        raise c.fail("extra", f"expected a mapping, got {_kind(data.get('extra'))}")
    for block in FREE_BLOCKS[1:]:
        if block in data:
            if not isinstance(data[block], dict):
                raise c.fail(block, f"expected a mapping, got {_kind(data[block])}")
            extra[block] = data[block]
    return extra


def _spectrum(c: _Checker, raw: Any) -> BackgroundSpectrum:
    if raw is None or raw == "natural":
        return BackgroundSpectrum()
    if isinstance(raw, str):
        raise c.fail(
            "background_spectrum", f"unknown spectrum {raw!r}; use 'natural' or a mapping"
        )
    c.mapping(raw, "background_spectrum", SPECTRUM_KEYS)
    default = BackgroundSpectrum()
    kw: dict[str, Any] = {}
    for key, attr in (
        ("continuum_weight", "continuum_weight"),
        ("continuum_index", "continuum_index"),
        ("e_min_keV", "e_min"),
        ("e_max_keV", "e_max"),
    ):
        if key in raw:
            kw[attr] = c.number(raw[key], f"background_spectrum.{key}", lo=0.0)
    if "lines" in raw:
        lines_raw = raw["lines"]
        if not isinstance(lines_raw, list):
            raise c.fail("background_spectrum.lines", "expected a list of [keV, weight]")
        lines = []
        for i, ln in enumerate(lines_raw):
            e, w = c.vector(ln, f"background_spectrum.lines[{i}]", 2)
            if e <= 0 or w < 0:
                raise c.fail(f"background_spectrum.lines[{i}]", "needs energy > 0, weight >= 0")
            lines.append((float(e), float(w)))
        kw["lines"] = tuple(lines)
    try:
        return BackgroundSpectrum(**{**default.__dict__, **kw})
    except ValueError as err:
        raise c.fail("background_spectrum", str(err)) from None


def scenario_dirs() -> list[Path]:
    """Where bundled scenarios live: the source tree's config/scenarios, then the installed
    share directory (ament / pip data_files)."""
    import sys

    here = Path(__file__).resolve().parents[2] / "config" / "scenarios"
    share = Path(sys.prefix) / "share" / "gamma_loc" / "config" / "scenarios"
    return [d for d in (here, share) if d.is_dir()]


def find_scenario(name_or_path: str | Path) -> Path:
    """A scenario path: the argument itself if it is a file, else a bundled scenario by name
    ("cs137_room" or "cs137_room.yaml"). Raises ScenarioError listing the bundled names."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    stem = p.name.removesuffix(".yaml")
    for d in scenario_dirs():
        candidate = d / f"{stem}.yaml"
        if candidate.is_file():
            return candidate
    known = sorted({f.stem for d in scenario_dirs() for f in d.glob("*.yaml")})
    raise ScenarioError(
        p, "file", f"no such file or bundled scenario; bundled: {', '.join(known)}"
    )
