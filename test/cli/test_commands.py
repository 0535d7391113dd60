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


def run_with_notes(args):
    """say hello, with notes

    The description, shown before the options.

    after the options:
    NAME: who is greeted; shown after the options,
    before the examples.

    example:
      fan_ros hello --name you
    """
    return 0


def test_notes_after_the_options_go_to_the_epilog_without_their_marker_line():
    sub = argparse.ArgumentParser(prog="fan_ros").add_subparsers(dest="command")
    hello = add_command(sub, "hello", run_with_notes)
    assert hello.description == "The description, shown before the options."
    assert hello.epilog == ("NAME: who is greeted; shown after the options,\nbefore the examples.\n\n"
                            "example:\n  fan_ros hello --name you")
    text = hello.format_help()
    assert "after the options:" not in text
    assert text.index("The description") < text.index("options:") < text.index("NAME: who") < text.index("example:")


#: The CLI modules whose subcommands are all declared with add_command.
DECLARED_BY_ADD_COMMAND = {"bag_cmd", "run_cmd", "serve_cmd", "sim_cmd", "stats_cmd", "study_cmd"}


def test_the_cli_commands_are_documented_by_their_run_functions():
    from fan_ros.cli.main import build_parser

    def commands(parser):
        """(help line, parser) of every subcommand below `parser`."""
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                helps = {choice.dest: choice.help for choice in action._choices_actions}
                for name, child in action.choices.items():
                    yield helps[name], child
                    yield from commands(child)

    documented = set()
    for help_line, parser in commands(build_parser()):
        run = parser.get_default("func")
        if run is None or run.__module__.rpartition(".")[2] not in DECLARED_BY_ADD_COMMAND:  # a group, or another way
            continue
        expected = add_command(argparse.ArgumentParser().add_subparsers(), "x", run)
        assert (help_line, parser.description, parser.epilog) == (run.__doc__.strip().split("\n")[0], expected.description,
                                                                  expected.epilog), parser.prog
        documented.add(parser.prog.removeprefix("fan_ros "))
    assert {"stats compute", "stats protocols", "sim demos", "serve", "run", "study", "train", "bag info"} <= documented


def test_every_argument_of_every_command_says_what_it_is_and_its_default():
    """`--help` complete: each positional and option has a help text, and an option with a default that is not
    empty, None or False states it (the parser adds no defaults by itself)."""
    from fan_ros.cli.main import build_parser

    def commands(parser, prog="fan_ros"):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    yield f"{prog} {name}", child
                    yield from commands(child, f"{prog} {name}")

    missing, undefaulted, seen = [], [], 0
    for prog, parser in commands(build_parser()):
        for action in parser._actions:
            if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            seen += 1
            name = "/".join(action.option_strings) or action.dest
            if not action.help:
                missing.append(f"{prog} {name}")
            elif (not action.required and action.default not in (None, False, "", [], argparse.SUPPRESS)
                  and "default" not in action.help):
                undefaulted.append(f"{prog} {name} (default {action.default!r})")
    assert seen > 100
    assert missing == [] and undefaulted == []
