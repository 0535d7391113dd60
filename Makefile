# fan_ros developer entry points. Every target that runs Python first makes sure .venv is bootstrapped
# (tools/bootstrap_venv.sh is a no-op in well under a second when its stamp is current).
SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := test

PYTHON_VENV := .venv/bin/python
PYTEST_ARGS ?=

.PHONY: venv test demo bags bench bench-training clean distclean

venv:
	@tools/bootstrap_venv.sh

# A random ROS domain per run, discovery kept on this host, so parallel runs and other machines don't meet.
test: venv
	@export ROS_DOMAIN_ID=$$(( RANDOM % 100 + 1 )) ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; \
	echo "make test: ROS_DOMAIN_ID=$$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"; \
	$(PYTHON_VENV) -m pytest test -q $(PYTEST_ARGS)

demo: venv
	$(PYTHON_VENV) -m fan_ros.demo

bags: venv
	$(PYTHON_VENV) tools/make_sample_bags.py

# The benchmarks that finish in minutes; the policy-training ones (hours at their defaults) run with
# `make bench-training` or one at a time (their commands and results are in bench/results/).
BENCH_TRAINING := bench/single_task.py bench/vision_policy.py
bench: venv
	@shopt -s nullglob; files=(bench/*.py); \
	if [ $${#files[@]} -eq 0 ]; then echo "make bench: no bench/*.py"; exit 0; fi; \
	for f in "$${files[@]}"; do case " $(BENCH_TRAINING) " in *" $$f "*) continue;; esac; \
	echo "== $$f"; $(PYTHON_VENV) "$$f"; done

bench-training: venv
	@for f in $(BENCH_TRAINING); do echo "== $$f"; $(PYTHON_VENV) "$$f"; done

# Build products and caches; keeps .venv (use distclean to drop it too).
clean:
	rm -rf build *.egg-info .pytest_cache .hypothesis
	find . -path ./.venv -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf .venv
