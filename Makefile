# Entry points of the workspace. `make run` and `make test` set up on their own.
.PHONY: setup run lint test test-realtime conformance colcon bench clean help
SHELL := /bin/bash
VENV := .venv
ENV := source scripts/env.sh &&

help:
	@echo "make setup   - create .venv, install pinned deps, build exo_msgs, install the packages"
	@echo "make run     - the paper's 30 s experiment through the node graph; bag under runs/"
	@echo "make lint    - ruff over the whole tree (ruff.toml)"
	@echo "make test    - lint, then the test suite (without the wall-clock tests; its last line says so)"
	@echo "make test-realtime - the wall-clock tests (node faults, bridge conformance)"
	@echo "make conformance [BRIDGE=\"COMMAND\"] - the bridge conformance suite against the"
	@echo "               simulated plant, or against COMMAND (a command that starts a bridge)"
	@echo "make colcon  - build the workspace with colcon against the venv prefix (as CI does)"
	@echo "make bench   - run the benchmarks in bench/"

setup:
	@bash scripts/setup.sh

run: setup
	@$(ENV) bash scripts/run_rig.sh

lint: setup
	@$(ENV) ruff check .

test: lint
	@$(ENV) python -m pytest

test-realtime: setup
	@$(ENV) EXO_REALTIME_TESTS=1 python -m pytest test/test_node_faults.py test/conformance

# The bridge conformance suite (docs/BRIDGE_CONTRACT.md): against the simulated plant, or
# against BRIDGE, any command that starts a node speaking the contract in the test's ROS
# domain. Fails when a test fails or none ran. BRIDGE_COMMAND_TIMEOUT_S, BRIDGE_RATE_HZ,
# BRIDGE_SLACK_S, BRIDGE_RESET_SERVICE describe the bridge (see the suite's docstring).
BRIDGE ?=
conformance: export EXO_CONFORMANCE = 1
conformance: export EXO_BRIDGE_CMD = $(BRIDGE)
conformance: setup
	@$(ENV) $(foreach v,COMMAND_TIMEOUT_S RATE_HZ SLACK_S RESET_SERVICE,$(if $(filter undefined,$(origin BRIDGE_$(v))),,EXO_BRIDGE_$(v)='$(BRIDGE_$(v))')) \
		python -m pytest test/conformance

colcon: setup
	@$(ENV) bash scripts/colcon_build.sh

bench: setup
	@$(ENV) for b in bench/bench_*.py; do echo "== $$b"; python "$$b" || exit 1; done

clean:
	rm -rf build install log
