"""What every gamma_loc node shares: parameter specs, QoS presets and the ``main()`` pattern.

Each node module declares its interface statically so that docs and tests can read it without
starting ROS::

    PARAMETERS = [ParamSpec("publish_period", 0.1, "seconds between batches", (0.001, 10.0))]
    TOPICS = [TopicSpec("/gamma_camera/events", "sensor_msgs/msg/PointCloud2", "pub", "events")]

:func:`declare_parameters` declares them with descriptors (description, range, read-only) and
installs one on-set callback that refuses bad values with the parameter's name and allowed range,
both at start-up (overrides) and at run time.
"""

from __future__ import annotations

import array
import contextlib
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

# The QoS presets live with the message adapters (the tools use them too); nodes import them here.
from msg_adapters.qos import latched_qos, reliable_qos

__all__ = [
    "ParamSpec", "ParamValue", "ParameterRejected", "TopicSpec", "declare_parameters",
    "energy_windows_error", "latched_qos", "parameter_rejected", "reliable_qos", "run_node",
    "type_name",
]  # fmt: skip

ParamValue = bool | int | float | str | list


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: ParamValue
    description: str
    range: tuple[float, float] | None = None  # inclusive, for int and float parameters
    choices: Sequence[str] | None = None  # for string parameters
    read_only: bool = False
    length: int | None = None  # exact length for array parameters
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)  # -> reason

    @property
    def type_name(self) -> str:
        return type_name(self.default)

    def allowed(self) -> str:
        if self.range is not None:
            return f"[{self.range[0]:g}, {self.range[1]:g}]"
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        if self.length is not None:
            return f"{self.length} values"
        return f"any {self.type_name}"

    def type_error(self, value: Any) -> str:
        return (
            f"{self.name}: expected {self.type_name} (allowed: {self.allowed()}), "
            f"got {type_name(value)} ({value!r})"
        )

    def validate(self, value: Any) -> str | None:
        """None if ``value`` is acceptable, else the reason it is not."""
        want = self.type_name
        got = type_name(value)
        if got != want and not (want == "double" and got == "integer"):
            return self.type_error(value)
        if isinstance(value, array.array):  # how rclpy hands over arrays set at run time
            value = value.tolist()
        if self.range is not None:
            values = value if isinstance(value, list) else [value]
            lo, hi = self.range
            for v in values:
                if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
                    return f"{self.name}: {v!r} is outside the allowed range [{lo:g}, {hi:g}]"
        if self.choices is not None and value not in self.choices:
            return f"{self.name}: {value!r} is not one of {', '.join(self.choices)}"
        if self.length is not None and isinstance(value, list) and len(value) != self.length:
            return f"{self.name}: expected {self.length} values, got {len(value)}"
        if self.check is not None:
            reason = self.check(value)
            if reason:
                return f"{self.name}: {reason}"
        return None


@dataclass(frozen=True)
class TopicSpec:
    topic: str
    type_name: str  # 'pkg/msg/Name'
    direction: str  # 'pub' | 'sub' | 'srv'
    description: str
    qos: str = "default"  # human description for docs: 'reliable, transient local, depth 1'


def type_name(value: Any) -> str:
    """ROS parameter type name of a Python value."""
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, array.array):
        value = value.tolist()
    if isinstance(value, list | tuple):
        if not value:
            return "double_array"
        inner = type_name(value[0])
        return {
            "double": "double_array",
            "integer": "integer_array",
            "string": "string_array",
            "bool": "bool_array",
        }[inner]
    return type(value).__name__


class ParameterRejected(SystemExit):
    """Raised at start-up when an override is invalid: the process exits with the reason."""


def energy_windows_error(value, empty: str) -> str | None:
    """A ParamSpec check for a list of isotope names or ``LO:HI`` keV windows: None when every
    entry resolves to an energy window, else the reason (``empty`` for an empty list)."""
    from gamma_loc.imaging.config import ImagingConfig
    from gamma_loc.imaging.pipeline import resolve_window

    if not value:
        return empty
    for v in value:
        try:
            resolve_window(str(v), ImagingConfig())
        except (KeyError, ValueError) as err:
            return str(err).strip("'\"")
    return None


def declare_parameters(node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node``; returns the values. Exits with a reason on bad overrides."""
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.parameter import Parameter

    by_name = {s.name: s for s in specs}

    def on_set(params: list[Parameter]) -> SetParametersResult:
        for p in params:
            spec = by_name.get(p.name)
            if spec is None or p.type_ == Parameter.Type.NOT_SET:
                continue  # NOT_SET: a typed declaration without a value (see _declare)
            reason = spec.validate(p.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    _explain_wrong_types(node, by_name)
    return {spec.name: _declare(node, spec) for spec in specs}


def _explain_wrong_types(node, by_name: dict[str, ParamSpec]) -> None:
    """rclpy refuses a wrong-typed value before any on-set callback runs, with a reason that
    names neither the parameter nor its range. The parameter service sets values through
    ``set_parameters_atomically``, so that is where the reason is put right."""
    plain_set_atomically = node.set_parameters_atomically

    def set_parameters_atomically(parameter_list):
        result = plain_set_atomically(parameter_list)
        if not result.successful and result.reason.startswith("Wrong parameter type"):
            for p in parameter_list:
                spec = by_name.get(p.name)
                if spec is not None:
                    result.reason = spec.validate(p.value) or spec.type_error(p.value)
                    break
        return result

    node.set_parameters_atomically = set_parameters_atomically


def _descriptor(spec: ParamSpec):
    """The ParameterDescriptor of a spec: description with the allowed values, range, read-only."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    desc = ParameterDescriptor(
        description=f"{spec.description} (allowed: {spec.allowed()})",
        read_only=spec.read_only,
    )
    if spec.range is not None and spec.type_name == "double":
        desc.floating_point_range = [
            FloatingPointRange(from_value=float(spec.range[0]), to_value=float(spec.range[1]))
        ]
    elif spec.range is not None and spec.type_name == "integer":
        desc.integer_range = [
            IntegerRange(from_value=int(spec.range[0]), to_value=int(spec.range[1]), step=1)
        ]
    return desc


def _declare(node, spec: ParamSpec) -> Any:
    """Declare one parameter; its value (override or default), checked against the spec."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.parameter import Parameter

    desc = _descriptor(spec)
    default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
    try:
        if isinstance(default, list) and not default:
            # rclpy types an empty-list default as BYTE_ARRAY, which then refuses every
            # real value: declare the spec's array type, then set the empty default.
            ptype = getattr(Parameter.Type, spec.type_name.upper())
            param = node.declare_parameter(spec.name, ptype, desc)
            if param.type_ == Parameter.Type.NOT_SET:
                node.set_parameters([Parameter(spec.name, ptype, [])])
                param = node.get_parameter(spec.name)
        else:
            param = node.declare_parameter(spec.name, default, desc)
    except (InvalidParameterValueException, InvalidParameterTypeException) as err:
        msg = f"{node.get_name()}: invalid parameter {spec.name} (allowed: {spec.allowed()}): "
        raise parameter_rejected(node, msg + str(err).splitlines()[0]) from err
    reason = spec.validate(param.value)
    if reason:
        raise parameter_rejected(node, f"{node.get_name()}: invalid parameter {reason}")
    return param.value


def parameter_rejected(node, reason: str) -> ParameterRejected:
    """The start-up error; ``node`` is destroyed here, since its constructor will not return it
    to ``run_node`` (left to the garbage collector after shutdown, DDS teardown can hang)."""
    with contextlib.suppress(Exception):  # the reason must reach the user whatever teardown says
        node.destroy_node()
    return ParameterRejected(reason)


def run_node(make_node: Callable[[], Any], args: list[str] | None = None) -> int:
    """The demo_nodes_py ``main()`` pattern with clean shutdown and one-line start-up errors."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    if _print_help(make_node, sys.argv[1:] if args is None else args[1:]):
        return 0
    node = None
    try:
        try:
            rclpy.init(args=args)
        except Exception as err:  # rcl reports bad --ros-args as RCLError
            print(f"error: {str(err).splitlines()[0]}", file=sys.stderr)
            return 2
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if rclpy.ok():  # while running: a real error
            raise
        # raised by rclpy inside a callback while a signal shut its context down: a stop
    except ParameterRejected as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            _close(node)
        if rclpy.ok():
            rclpy.try_shutdown()
    return 0


def _print_help(make_node: Callable[[], Any], argv: list[str]) -> bool:
    """``NODE --help`` (before any ``--ros-args``) prints usage and parameters, starts nothing."""
    own = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    if not {"-h", "--help"} & set(own):
        return False
    module = sys.modules.get(getattr(make_node, "__module__", ""), None)
    name = getattr(module, "NODE_NAME", None) or getattr(module, "__name__", "node").split(".")[-1]
    doc = (getattr(module, "__doc__", None) or "").strip().splitlines()
    print(f"usage: {name} [--ros-args -p NAME:=VALUE ... --params-file FILE ...]")
    if doc:
        print(f"\n{doc[0]}")
    params = getattr(module, "PARAMETERS", [])
    if params:
        print("\nparameters:")
        for spec in params:
            print(f"  {spec.name} ({spec.type_name}, {spec.default!r}): {spec.description}")
    return True


def _close(node) -> None:
    """The node's own ``close()`` (worker threads, transports) if it has one, then
    ``destroy_node()`` even if that failed."""
    close = getattr(node, "close", None)
    try:
        if callable(close):
            close()
    finally:
        node.destroy_node()
