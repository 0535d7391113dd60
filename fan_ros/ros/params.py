"""Declaring parameters with descriptions (every parameter of every node says what it is for)."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

__all__ = ["declare", "ParameterError"]


class ParameterError(ValueError):
    """A parameter has a value the node cannot work with; the message names the parameter."""


def declare(node: Node, name: str, default: Any, description: str, *, read_only: bool = False,
            dynamic_typing: bool = False) -> Any:
    """Declare `name` with a description and return its value (`dynamic_typing`: any type, e.g. 3 or '0,3')."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only, dynamic_typing=dynamic_typing)
    return node.declare_parameter(name, default, descriptor).value
