"""Any rclpy message -> plain Python (dicts, lists, numbers, strings), for JSON or text output.

Generic over generated message classes: fields come from ``get_fields_and_field_types()``,
so new message types need no code here. Arrays arrive as ``array.array``, numpy arrays,
``bytes`` or lists depending on the field; all become lists. A length limit replaces huge
arrays by a summary (``{"length", "head", "truncated"}``) so that a point cloud does not flood
a terminal; text output uses a short limit, JSON a generous one.
"""

from __future__ import annotations

import array
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import yaml

TEXT_ARRAY_LIMIT = 8
JSON_ARRAY_LIMIT = 100_000
_HEAD = 16


def is_message(value: object) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def _scalar(value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    return value


def _sequence(values: Sequence[Any], limit: int | None) -> Any:
    n = len(values)
    if limit is not None and n > limit:
        head = [to_plain(v, limit) for v in values[: min(_HEAD, limit)]]
        return {"length": n, "head": head, "truncated": True}
    return [to_plain(v, limit) for v in values]


# Single-byte fields (``byte``/``char``, e.g. DiagnosticStatus.level) arrive as 1-byte bytes.
_BYTE_TYPES = frozenset({"octet", "byte", "char", "uint8", "int8"})


def _field_value(value: Any, field_type: str, limit: int | None) -> Any:
    if field_type in _BYTE_TYPES and isinstance(value, bytes | bytearray) and len(value) == 1:
        return value[0]  # a number, as the .msg constants (OK=0, WARN=1...) compare with it
    return to_plain(value, limit)


def to_plain(value: Any, limit: int | None = JSON_ARRAY_LIMIT) -> Any:
    """A message or field value as plain Python; arrays over ``limit`` items summarised."""
    if is_message(value):
        return {
            name: _field_value(getattr(value, name), field_type, limit)
            for name, field_type in type(value).get_fields_and_field_types().items()
        }
    if isinstance(value, bytes | bytearray | memoryview):
        return _sequence(list(bytes(value)), limit)
    if isinstance(value, np.ndarray):
        return _sequence(value.tolist(), limit)
    if isinstance(value, array.array):
        return _sequence(value.tolist(), limit)
    if isinstance(value, list | tuple):
        return _sequence(value, limit)
    return _scalar(value)


def message_to_dict(msg: Any, limit: int | None = JSON_ARRAY_LIMIT) -> dict[str, Any]:
    if not is_message(msg):
        raise TypeError(f"not a ROS message: {type(msg).__name__}")
    return to_plain(msg, limit)


def _text_summaries(value: Any) -> Any:
    """Summary dicts become a YAML list of the head items and one ``...`` line, so nested
    messages inside a shortened array still print as YAML (not as a quoted Python repr)."""
    if isinstance(value, dict):
        if value.get("truncated") is True and set(value) == {"length", "head", "truncated"}:
            head = [_text_summaries(v) for v in value["head"]]
            more = value["length"] - len(head)
            return [*head, f"... {more} more ({value['length']} items)"]
        return {k: _text_summaries(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_text_summaries(v) for v in value]
    return value


class _EchoDumper(yaml.SafeDumper):
    """Messages as blocks (``ros2 topic echo``), arrays of plain values on one line."""


def _represent_dict(dumper: yaml.SafeDumper, data: dict) -> Any:
    return dumper.represent_mapping("tag:yaml.org,2002:map", data.items(), flow_style=False)


def _represent_list(dumper: yaml.SafeDumper, data: list) -> Any:
    flat = all(not isinstance(v, dict | list) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flat)


_EchoDumper.add_representer(dict, _represent_dict)
_EchoDumper.add_representer(list, _represent_list)


def plain_to_text(plain: Any) -> str:
    """YAML like ``ros2 topic echo``: nested messages as blocks, arrays of numbers in flow."""
    text = yaml.dump(_text_summaries(plain), Dumper=_EchoDumper, sort_keys=False, width=99)
    return text.removesuffix("...\n").rstrip()


def message_to_text(msg: Any, limit: int = TEXT_ARRAY_LIMIT) -> str:
    """YAML text like ``ros2 topic echo``, arrays longer than ``limit`` shortened."""
    return plain_to_text(message_to_dict(msg, limit))


class FieldError(KeyError):
    """``--field a.b`` names no field of the message: the message says which part."""

    def __str__(self) -> str:
        return str(self.args[0])


def select_field(plain: Any, path: str) -> Any:
    """``a.b.2.c`` of a plain message: names for fields, numbers for array items."""
    value = plain
    done: list[str] = []
    for part in path.split("."):
        if isinstance(value, dict) and part in value:
            value = value[part]
        elif isinstance(value, list) and part.lstrip("-").isdigit() and -len(value) <= int(
            part
        ) < len(value):
            value = value[int(part)]
        else:
            where = ".".join(done) or "the message"
            names = ", ".join(value) if isinstance(value, dict) else f"{len(value)} items"
            if not isinstance(value, dict | list):
                names = "a value, no fields"
            raise FieldError(f"{path}: {where} has no {part!r} ({names})")
        done.append(part)
    return value


def decoded_points(msg: Any, count: int) -> list[dict[str, Any]]:
    """The first ``count`` points of a PointCloud2, one ``{field: value}`` mapping each."""
    from msg_adapters.pointcloud import pointcloud2_to_array

    points = np.ravel(pointcloud2_to_array(msg))[: max(0, count)]
    return [{name: _point_value(point[name]) for name in points.dtype.names} for point in points]


def _point_value(value: Any) -> Any:
    if isinstance(value, np.ndarray):  # a multi-value field (e.g. a covariance)
        return [_scalar(v) for v in value.ravel().tolist()]
    return _scalar(value)
