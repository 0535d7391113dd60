# fan_ros developer entry points. Every target that runs Python first makes sure .venv is bootstrapped
# (tools/bootstrap_venv.sh is a no-op in well under a second when its stamp is current).
SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := test

PYTHON_VENV := .venv/bin/python
PYTEST_ARGS ?=
# two worker processes, each running whole test files (module fixtures are built once); TEST_WORKERS=0 runs serially
TEST_WORKERS ?= 2
PYTEST_RUN = $(PYTHON_VENV) -m pytest test -q -rs -n $(TEST_WORKERS) --dist loadfile

.PHONY: venv lint test test-fast demo bags bench bench-tiny bench-training mutants clean distclean

venv:
	@tools/bootstrap_venv.sh

# ruff over the whole tree (ruff.toml: pyflakes, pycodestyle errors, bugbear); `make test` runs it first
lint: venv
	@.venv/bin/ruff check --quiet . && echo "make lint: ruff check passed"

# A random ROS domain per run, discovery kept on this host, so parallel runs and other machines don't meet.
test: venv lint
	@export ROS_DOMAIN_ID=$$(( RANDOM % 100 + 1 )) ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; \
	echo "make test: ROS_DOMAIN_ID=$$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"; \
	$(PYTEST_RUN) $(PYTEST_ARGS)

# the same without the tests marked slow (the README walk-through, the quick study, ...): for the edit-test loop;
# CI and `make test` run everything
test-fast: venv lint
	@export ROS_DOMAIN_ID=$$(( RANDOM % 100 + 1 )) ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; \
	echo "make test-fast: ROS_DOMAIN_ID=$$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"; \
	$(PYTEST_RUN) -m "not slow" $(PYTEST_ARGS)

demo: venv
	$(PYTHON_VENV) -m fan_ros.cli.main demo

bags: venv
	$(PYTHON_VENV) tools/make_sample_bags.py

# The benchmarks (tools/run_bench.py holds the groups): `make bench` the ones that finish in minutes and need no
# input, `make bench-training` the policy-training ones (hours at their defaults), `make bench-tiny` make bench's
# group with tiny arguments (about a minute: checks they run and print their figures; the numbers mean nothing).
# The ones that read other runs' results are listed, not run. Commands and results: bench/results/.
bench: venv
	@$(PYTHON_VENV) tools/run_bench.py

bench-tiny: venv
	@$(PYTHON_VENV) tools/run_bench.py --tiny

bench-training: venv
	@$(PYTHON_VENV) tools/run_bench.py --training

# Mutation testing of fan_ros/core and fan_ros/bagio (tools/mutants.py): mutmut, pinned in
# requirements/mutation.txt and installed into .venv by this target only, runs in a copy of the working tree
# (build/mutants/tree), never in the checkout; incremental and resumable. Prints the kill rate, writes
# build/mutants/{summary.json,summary.md,survivors.txt}. MUTANTS_ARGS="--modules fan_ros/core/normalizer.py"
# narrows it, "--fresh" starts over; MUTANTS_JOBS (default 1) and MUTANTS_NICE (default 10) set the load.
# Other modules: MUTANTS_ARGS="--group runtime|stats_client|calibration|report|tasks [--sample N --seed S]"
# (results in build/mutants/<group>/; the groups and their numbers: bench/results/mutants.md, issue 29).
MUTANTS_ARGS ?=
mutants: venv
	@stamp=.venv/.mutation-stamp; key=$$(cat requirements/mutation.txt requirements/python.txt | sha256sum); \
	if [ ! -f $$stamp ] || [ "$$(cat $$stamp)" != "$$key" ]; then \
	echo "make mutants: installing requirements/mutation.txt into .venv"; \
	$(PYTHON_VENV) -m pip install -q --disable-pip-version-check -r requirements/mutation.txt \
	-c requirements/python.txt 2> >(grep -v 'is ignored: it is neither a file nor a directory' >&2); \
	echo "$$key" > $$stamp; fi; \
	$(PYTHON_VENV) tools/mutants.py $(MUTANTS_ARGS)

# Build products and caches; keeps .venv (use distclean to drop it too).
clean:
	rm -rf build *.egg-info .pytest_cache .hypothesis
	find . -path ./.venv -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf .venv
