"""The architecture's dependency rule (docs/architecture.md), read from the source: which fan_ros package may
import which, that nothing but the CLI imports the CLI or the nodes, that sim_bridge uses only public fan_ros
modules, that every package has an errors.py whose errors are FanErrors, and that the nodes stay thin."""

from __future__ import annotations

import ast
import importlib
import inspect
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "fan_ros"

#: package (or top-level module) of fan_ros -> the fan_ros packages it may import (besides itself)
ALLOWED = {
    "core": set(),
    "config": {"core"},
    "bagio": {"core"},
    "ros": {"core", "bagio", "config"},
    "calibration": {"core", "bagio", "config"},
    "teleop": {"core", "bagio", "calibration", "config"},
    "policy": {"core", "bagio", "config"},
    "demos": {"core", "bagio", "policy", "config", "sim_bridge"},
    "viz": {"core", "bagio", "config"},
    "study": {"core", "bagio", "config", "calibration", "demos", "policy", "sim_bridge"},
    "nodes": {"core", "bagio", "config", "ros", "calibration", "teleop", "policy"},
    "cli": None,  # anything
    "__init__": set(),
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, source: str | None = None) -> set[str]:
    """Every absolute module name `path` imports (relative imports resolved), at any depth of the file."""
    name = _module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text() if source is None else source, str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                found.add(target)
                found.update(f"{target}.{alias.name}" for alias in node.names)  # `from . import qos`
            else:
                found.add(node.module or "")
    return found


def _violations(path: Path, source: str | None = None) -> list[str]:
    mine = _fan_ros_part(_module_name(path))
    assert mine in ALLOWED, f"{path}: package {mine!r} is not in the dependency rule; add it there first"
    allowed = ALLOWED[mine]
    if allowed is None:
        return []
    out = []
    for module in _imports(path, source):
        other = _fan_ros_part(module)
        if other is not None and other != mine and other not in allowed:
            out.append(f"{path.relative_to(ROOT)} imports {module} ({mine} -> {other})")
    return out


def _fan_ros_part(module: str) -> str | None:
    """The fan_ros package a module name belongs to ("sim_bridge" for the simulator), or None."""
    parts = module.split(".")
    if parts[0] == "sim_bridge":
        return "sim_bridge"
    if parts[0] != "fan_ros":
        return None
    return parts[1] if len(parts) > 1 else "__init__"


def _sources(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_fan_ros_package_imports_only_what_the_dependency_rule_allows():
    broken = [line for path in _sources(PACKAGE) for line in _violations(path)]
    assert not broken, "\n".join(broken)


def test_sim_bridge_uses_only_public_fan_ros_modules_of_core_ros_and_config():
    broken = []
    for path in _sources(ROOT / "sim_bridge"):
        for module in _imports(path):
            if not module.startswith("fan_ros"):
                continue
            part = _fan_ros_part(module)
            private = [p for p in module.split(".") if p.startswith("_")]
            if private or part not in {"core", "ros", "config"}:
                broken.append(f"{path.relative_to(ROOT)} imports {module}")
    assert not broken, "\n".join(broken)


@pytest.mark.parametrize("where, source", [
    ("core/statistics.py", "from ..policy import train\n"),
    ("bagio/reader.py", "import fan_ros.ros.qos\n"),
    ("policy/train.py", "def f():\n    from ..cli.main import main\n"),  # inside a function too
    ("nodes/policy.py", "from ..study.runner import StudyConfig\n"),
])
def test_the_rule_checker_reports_a_forbidden_import(where, source):
    assert _violations(PACKAGE / where, source)


PACKAGES_WITH_ERRORS = ["core", "bagio", "ros", "calibration", "policy", "demos", "study", "teleop", "cli"]


@pytest.mark.parametrize("package", PACKAGES_WITH_ERRORS)
def test_every_error_a_package_defines_is_a_fan_error(package):
    from fan_ros.core.errors import FanError

    assert (PACKAGE / package / "errors.py").is_file()
    module = importlib.import_module(f"fan_ros.{package}.errors")
    classes = [c for _, c in inspect.getmembers(module, inspect.isclass)
               if c.__module__ == module.__name__ and issubclass(c, Exception) and not issubclass(c, Warning)]
    assert classes, f"fan_ros.{package}.errors defines no error"
    assert all(issubclass(c, FanError) for c in classes), [c for c in classes if not issubclass(c, FanError)]


def test_no_error_class_is_defined_outside_an_errors_module():
    outside = []
    for path in _sources(PACKAGE):
        if path.name == "errors.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and node.name.endswith("Error"):
                outside.append(f"{path.relative_to(ROOT)}: {node.name}")
    assert not outside, outside


def test_library_code_raises_no_bare_builtin_or_base_errors():
    """A user's `except FanError` catches every error fan_ros raises on purpose; bare ValueError/RuntimeError
    (or the base FanError, which names no kind) would slip past or say nothing. The CLI too: its own errors are
    fan_ros.cli.errors'."""
    bare = []
    for path in _sources(PACKAGE):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and isinstance(node.exc.func, ast.Name):
                if node.exc.func.id in {"ValueError", "RuntimeError", "TypeError", "KeyError", "FanError"}:
                    bare.append(f"{path.relative_to(ROOT)}:{node.lineno} raises {node.exc.func.id}")
    assert not bare, "\n".join(bare)


def _lines_of_code(source: str) -> int:
    """Lines that hold code: not blank, not only a comment, not part of a docstring (module, class, function)."""
    import io
    import tokenize

    docstring_lines: set[int] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                docstring_lines.update(range(first.lineno, first.end_lineno + 1))
    code_lines: set[int] = set()
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER}
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type not in skip:
            code_lines.update(range(token.start[0], token.end[0] + 1))
    return len(code_lines - docstring_lines)


def test_the_line_counter_skips_docstrings_comments_and_blank_lines():
    source = '"""module\n\ndoc"""\n# a comment\n\nx = 1  # counted\n\n\ndef f():\n    """doc"""\n    return (x +\n            2)\n'
    assert _lines_of_code(source) == 4  # x = 1; def f(); return (x +; 2)


#: the nodes are parameters, pub/sub, timers and services over the packages (docs/architecture.md)
NODE_LINES_OF_CODE = 150


@pytest.mark.parametrize("path", _sources(PACKAGE / "nodes"), ids=lambda p: p.name)
def test_every_node_stays_thin(path):
    assert _lines_of_code(path.read_text()) <= NODE_LINES_OF_CODE


def test_no_two_test_files_share_a_name():
    """The test folders are not packages (rootdir conftest, `from conftest import`): pytest imports each test file by
    its bare name, so a second test/x/test_a.py beside test/y/test_a.py stops the whole run at collection."""
    from collections import defaultdict

    by_name: dict[str, list[str]] = defaultdict(list)
    for path in sorted((ROOT / "test").rglob("test_*.py")):
        by_name[path.name].append(str(path.relative_to(ROOT)))
    assert not {n: paths for n, paths in by_name.items() if len(paths) > 1}
