"""fan_ros.cli.commands.add_command: a subcommand documented by the docstring of the function that runs it."""

from __future__ import annotations

import argparse

import pytest

from fan_ros.cli.commands import add_command
from fan_ros.cli.errors import CommandDefinitionError


def run_it(args):
    """say hello

    Prints a greeting, the second paragraph of the description
    kept as written.

    examples:
      fan_ros hello --name you
    """
    return 0


def test_the_docstring_gives_help_description_and_examples():
    parser = argparse.ArgumentParser(prog="fan_ros")
    sub = parser.add_subparsers(dest="command")
    hello = add_command(sub, "hello", run_it)
    assert "say hello" in parser.format_help()
    assert hello.description == "Prints a greeting, the second paragraph of the description\nkept as written."
    assert hello.epilog == "examples:\n  fan_ros hello --name you"
    assert parser.parse_args(["hello"]).func is run_it
    text = hello.format_help()
    assert "kept as written." in text and text.rstrip().endswith("fan_ros hello --name you")


def test_a_command_without_a_docstring_is_refused():
    sub = argparse.ArgumentParser().add_subparsers()
    with pytest.raises(CommandDefinitionError, match="fan_ros bare: <lambda> has no docstring"):
        add_command(sub, "bare", lambda args: 0)
