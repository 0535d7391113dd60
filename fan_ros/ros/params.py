"""Declaring parameters with descriptions (every parameter of every node says what it is for), ranges where a
number has one (rclpy then refuses a value outside it, at startup and on `ros2 param set`), and read-only unless
the node applies a change while it runs."""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from ..core.errors import FanError
from ..core.parameters import Parameter
from .errors import ParameterError

__all__ = ["apply_live_changes", "declare", "declare_table"]


def declare(node: Node, name: str, default: Any, description: str, *, read_only: bool = False,
            dynamic_typing: bool = False, at_least: float | None = None, at_most: float | None = None) -> Any:
    """Declare `name` with a description and return its value (`dynamic_typing`: any type, e.g. 3 or '0,3').
    `at_least` / `at_most` bound a number (inclusive; the range is declared, so tools show it). A value that
    does not fit raises ParameterError naming the parameter."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only, dynamic_typing=dynamic_typing)
    if at_least is not None or at_most is not None:
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise ParameterError(f"parameter {name!r}: a range needs a numeric default, got {default!r}")
        if isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(at_least if at_least is not None else -2**62),
                                                     to_value=int(at_most if at_most is not None else 2**62), step=0)]
        else:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(at_least if at_least is not None else -1e300),
                to_value=float(at_most if at_most is not None else 1e300), step=0.0)]
    try:
        return node.declare_parameter(name, default, descriptor).value
    except ParameterException as exc:
        raise ParameterError(f"{node.get_name()}: parameter {name!r}: {exc}") from exc


def declare_table(node: Node, table: Sequence[Parameter]) -> dict[str, Any]:
    """Declare every parameter of `table` (read-only unless it is `live`) and return {name: value}."""
    return {p.name: declare(node, p.name, p.default, p.description, read_only=not p.live,
                            dynamic_typing=p.dynamic_typing, at_least=p.at_least, at_most=p.at_most)
            for p in table}


def apply_live_changes(node: Node, table: Sequence[Parameter], setters: Mapping[str, Callable[[Any], None]]) -> None:
    """Apply `ros2 param set` of each live parameter of `table` through its setter, which raises a FanError to
    refuse a value (the caller then sees the reason); a set of several parameters is applied whole or not at
    all. Every live parameter needs a setter, so none accepts a change and ignores it."""
    live = {p.name for p in table if p.live}
    if set(setters) != live:
        raise ParameterError(f"{node.get_name()}: live parameters {sorted(live)} need exactly one setter each, "
                             f"got setters for {sorted(setters)}")

    def on_set(params) -> SetParametersResult:
        applied: list[str] = []
        for param in params:
            if param.name in setters:
                try:
                    setters[param.name](param.value)
                except FanError as exc:
                    # one set is all or nothing: a refused parameter undoes the ones of its set applied before it
                    # (rclpy keeps every old value, so each setter gets back what it had, which it took before)
                    for name in reversed(applied):
                        setters[name](node.get_parameter(name).value)
                    return SetParametersResult(successful=False, reason=f"parameter {param.name!r}: {exc}")
                applied.append(param.name)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
