"""A node's parameters as data: name, default, what it is for, its range, whether it may change while the node
runs. The nodes declare a table of them (fan_ros.ros.params.declare_table); the tables live beside the code they
configure (e.g. fan_ros.policy.parameters), so a parameter's meaning and its checks are in one place and can be
read and tested without ROS."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

__all__ = ["Parameter", "LIFECYCLE", "describe_parameters", "help_requested", "node_help", "parameter_file"]


@dataclass(frozen=True)
class Parameter:
    name: str
    default: Any
    description: str
    #: inclusive bounds of a number (declared as its range, so rclpy refuses other values and tools show them)
    at_least: float | None = None
    at_most: float | None = None
    #: may change while the node runs (`ros2 param set`): the node applies it in its on-set callback
    live: bool = False
    #: any type (e.g. 3 or '0,3')
    dynamic_typing: bool = False


#: The managed nodes' switch (fan_ros.ros.lifecycle.ManagedNode): wait for a lifecycle manager, or come up active.
LIFECYCLE = Parameter("lifecycle", False, "true: start unconfigured and wait for a lifecycle manager (ros2 lifecycle "
                      "set NODE configure, then activate; nav2's lifecycle_manager); false: configure and activate at "
                      "startup, a refusal ending the node. The lifecycle services (~/change_state, ~/get_state) exist "
                      "either way")


def _bounds(p: Parameter) -> str:
    if p.at_least is None and p.at_most is None:
        return ""
    low = "" if p.at_least is None else f"{p.at_least:g}"
    high = "" if p.at_most is None else f"{p.at_most:g}"
    return f" [{low or '-inf'}, {high or 'inf'}]"


def describe_parameters(table: Sequence[Parameter]) -> str:
    """One entry per parameter: name, default, range, whether it can change while the node runs, what it is for."""
    lines = []
    for p in table:
        kind = "any type" if p.dynamic_typing else type(p.default).__name__
        change = "live (ros2 param set applies it)" if p.live else "read at start"
        lines.append(f"  {p.name} ({kind}, default {p.default!r}{_bounds(p)}; {change})")
        lines.append(f"      {p.description}")
    return "\n".join(lines)


def help_requested(argv: Sequence[str] | None) -> bool:
    """Whether a node's command line (program name first) asks for help before any --ros-args."""
    args = list(argv or [])[1:]
    if "--ros-args" in args:
        args = args[: args.index("--ros-args")]
    return any(a in ("-h", "--help") for a in args)


def node_help(executable: str, doc: str | None, table: Sequence[Parameter]) -> str:
    """What `<executable> --help` prints: the node's docstring and its parameters; the node is not started."""
    return (f"usage: {executable} [--ros-args -p NAME:=VALUE ...]   (also: fan_ros run {executable} ...)\n\n"
            f"{(doc or '').strip()}\n\nparameters:\n{describe_parameters(table)}\n")


def _yaml_value(value: Any) -> str:
    import json

    return json.dumps(value)  # JSON scalars and lists are YAML flow values: strings quoted, lists bracketed


def parameter_file(node: str, table: Sequence[Parameter], *, leave_out: Sequence[str] = ()) -> str:
    """A ROS 2 parameters file (`--params-file`) of `node`'s table at its defaults, each with its description and
    range as a comment; `leave_out` names parameters whose default is made at startup (a session's time)."""
    lines = [f"# {node}'s parameters at their defaults (fan_ros run {node} --help says the same). Copy, edit, then:",
             f"#   fan_ros run {node} --ros-args --params-file <this file>    (or ros2 run / a launch file's parameters)",
             f"{node}:", "  ros__parameters:"]
    for p in table:
        if p.name in leave_out:
            lines.append(f"    # {p.name}: made at startup ({p.description})")
            continue
        change = "live" if p.live else "read at start"
        lines.append(f"    # {p.description} ({change}{_bounds(p)})")
        lines.append(f"    {p.name}: {_yaml_value(p.default)}")
    return "\n".join(lines) + "\n"
