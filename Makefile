# Entry points of the workspace. `make run` and `make test` set up on their own.
.PHONY: setup run test test-realtime colcon bench clean help
SHELL := /bin/bash
VENV := .venv
ENV := source scripts/env.sh &&

help:
	@echo "make setup   - create .venv, install pinned deps, build exo_msgs, install the packages"
	@echo "make run     - the paper's 30 s experiment through the node graph; bag under runs/"
	@echo "make test    - the whole test suite"
	@echo "make colcon  - build the workspace with colcon against the venv prefix (as CI does)"
	@echo "make bench   - run the benchmarks in bench/"

setup:
	@bash scripts/setup.sh

run: setup
	@$(ENV) bash scripts/run_rig.sh

test: setup
	@$(ENV) python -m pytest

test-realtime: setup
	@$(ENV) EXO_REALTIME_TESTS=1 python -m pytest test/test_node_faults.py test/conformance

colcon: setup
	@$(ENV) bash scripts/colcon_build.sh

bench: setup
	@$(ENV) for b in bench/bench_*.py; do echo "== $$b"; python "$$b" || exit 1; done

clean:
	rm -rf build install log
