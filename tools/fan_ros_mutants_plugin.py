"""pytest plugin for `make mutants` only (tools/mutants.py loads it with -p; `make test` never does).

mutmut runs a fresh pytest session for every mutant, so the session fixture `sample_bags` (test/conftest.py:
tools/make_sample_bags.py in a subprocess, seconds) would be remade thousands of times. With
FAN_ROS_MUTANTS_SAMPLE_BAGS naming a folder that tools/mutants.py made once with the same script and the
unmutated code, the fixture is a fresh copy of that folder instead. What that gives up: a sample bag written by
a mutated bag writer; the writer's own tests still run under its mutants.
"""

from __future__ import annotations

import os
import shutil

import pytest


@pytest.hookimpl(tryfirst=True)
def pytest_fixture_setup(fixturedef, request):
    prebuilt = os.environ.get("FAN_ROS_MUTANTS_SAMPLE_BAGS")
    if fixturedef.argname != "sample_bags" or not prebuilt:
        return None
    out = request.getfixturevalue("tmp_path_factory").mktemp("sample_bags")
    shutil.copytree(prebuilt, out, dirs_exist_ok=True)
    # what pytest's own pytest_fixture_setup records, so the session reuses this value like the fixture's
    fixturedef.cached_result = (out, fixturedef.cache_key(request), None)
    return out
