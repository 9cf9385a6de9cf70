# NRV: the two commands are `make run` and `make test`. Each sets up what is missing first
# (venv + pinned packages, colcon build of ros2_ws) and skips it when nothing changed.
# `make help` lists the targets.

SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= python3.11
VENV   := .venv
VPY    := $(VENV)/bin/python
WS     := ros2_ws
ARGS   ?=

# DDS stays on loopback for everything the project starts, unless the user chose otherwise.
ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_AUTOMATIC_DISCOVERY_RANGE

VENV_STAMP := $(VENV)/.stamp
WS_STAMP   := $(WS)/install/.stamp
TOOLS_STAMP := $(VENV)/.ros2-tools.stamp
KERNEL_STAMP := $(VENV)/.kernel-cache.stamp
OCP_STAMP := $(VENV)/.ocp-nlp.stamp

# The real ROS 2 Jazzy command-line tools (ros2 pkg/run/topic/service/param/launch, launch,
# launch_ros, launch_testing) as wheels, where CI has them: $NRV_ROS2_TOOLS if set, else
# ../shared/ros2-tools beside the repository. Absent: the tests that need them skip.
ROS2_TOOLS ?= $(if $(NRV_ROS2_TOOLS),$(NRV_ROS2_TOOLS),$(abspath $(CURDIR)/../shared/ros2-tools))

# Everything whose change needs a new colcon build. Python modules need none: the ament_python
# packages are symlink installs of the top-level code, and data/launch files are installed as
# symlinks, so for those only an added/removed file matters (the directories' mtimes).
PY_PKGS := nrv_sim nrv_timers nrv_design nrv_ros nrv_bag nrv
WS_INPUTS := $(wildcard \
  $(WS)/src/*/package.xml $(WS)/src/*/setup.py $(WS)/src/*/setup.cfg \
  $(WS)/src/*/CMakeLists.txt $(WS)/src/*/resource \
  $(WS)/src/*/msg $(WS)/src/*/msg/*.msg $(WS)/src/*/srv $(WS)/src/*/srv/*.srv \
  $(WS)/src/*/launch $(WS)/src/*/launch/*/ \
  $(addsuffix /__init__.py,$(PY_PKGS)) \
  nrv_sim/data nrv_sim/data/*/ nrv_sim/launch nrv_sim/launch/*/)

# Run a command in the project environment (venv + sourced workspace overlay).
IN_ENV := . scripts/env.sh &&

.PHONY: help setup run test bench design docs-figures clean distclean check-deps

help:  ## list the targets
	@echo "NRV make targets (each one sets up what is missing first):"
	@echo "  make run      fly the paper's NRV closed loop over ROS 2 (nrv fly: design, timer, sim, recorder nodes) and print the summary"
	@echo "  make test     run the whole test suite (pytest); non-zero exit on any failure"
	@echo "  make bench    run every bench/*.py"
	@echo "  make design   run the timer-settings optimiser (python -m nrv_design.optimize)"
	@echo "  make docs-figures  regenerate the numbers the docs quote (docs/generated/numbers.json) and"
	@echo "               rewrite their generated blocks in README.md and docs/*.md (~2 min; not part of make test)"
	@echo "  make setup    only set up: venv .venv from requirements.txt + colcon build of ros2_ws"
	@echo "               (+ the real ros2/launch tools from NRV_ROS2_TOOLS or ../shared/ros2-tools when present)"
	@echo "  make clean    remove ros2_ws build/install/log, caches, egg-info (keeps .venv)"
	@echo "  make distclean  clean + remove .venv"
	@echo "  make check-deps check system tools (python3.11, cmake, g++, make)"
	@echo "Pass arguments with ARGS=..., e.g. make run ARGS=--json"
	@echo "Environment: ROS_AUTOMATIC_DISCOVERY_RANGE=$(ROS_AUTOMATIC_DISCOVERY_RANGE) (override to leave loopback)"
	@echo "Interactive shell in the project environment:  . scripts/env.sh"

check-deps:
	@scripts/check_deps.sh $(PYTHON) && echo "check-deps: ok"

# --- set-up ---------------------------------------------------------------------------------
# The venv: pinned requirements, then this project (editable, no dependency resolution).
$(VENV_STAMP): requirements.txt pyproject.toml
	@scripts/check_deps.sh $(PYTHON)
	@if [ ! -x $(VPY) ]; then echo "setup: creating venv $(VENV) with $(PYTHON)"; $(PYTHON) -m venv $(VENV); fi
	@echo "setup: pip install -r requirements.txt"
	@$(VPY) -m pip install -q --disable-pip-version-check -r requirements.txt
	@echo "setup: pip install -e . --no-deps"
	@PYTHONWARNINGS=ignore $(VPY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation --config-settings editable_mode=compat -e .
	@touch $@

# The colcon workspace (nrv_msgs interfaces + the four ament_python packages).
$(WS_STAMP): $(VENV_STAMP) $(WS_INPUTS)
	@scripts/check_deps.sh $(PYTHON)
	@echo "setup: colcon build in $(WS) (--symlink-install)"
	@export VIRTUAL_ENV="$(CURDIR)/$(VENV)" PATH="$(CURDIR)/$(VENV)/bin:$$PATH" \
	        AMENT_PREFIX_PATH="$(CURDIR)/$(VENV)" CMAKE_PREFIX_PATH="$(CURDIR)/$(VENV)" \
	        COLCON_PREFIX_PATH= PYTHONPATH= && \
	  cd $(WS) && colcon build --symlink-install \
	    --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$(CURDIR)/$(VPY)"
	@touch $@

# The ros2-tools (when present): their install.sh adds them to the venv and builds
# composition_interfaces into $(VENV)/opt/ros2-tools (scripts/env.sh sources it).
$(TOOLS_STAMP): $(VENV_STAMP)
	@if [ -x "$(ROS2_TOOLS)/install.sh" ]; then \
	  echo "setup: ROS 2 tools from $(ROS2_TOOLS)"; \
	  "$(ROS2_TOOLS)/install.sh" $(VENV) && echo "$(ROS2_TOOLS)" > $@; \
	else \
	  echo "setup: no ROS 2 tools at $(ROS2_TOOLS) (set NRV_ROS2_TOOLS): tests with ros2/launch will skip"; \
	fi

# The compiled flight kernel's cache (numba cache=True, nrv_sim/kernel/__pycache__): compiled here so
# the first run does not wait ~60 s; again when the kernel's sources change.
$(KERNEL_STAMP): $(WS_STAMP) $(wildcard nrv_sim/kernel/*.py) nrv_sim/kernel_rules.py nrv_sim/units.py
	@$(IN_ENV) python -m nrv_sim.kernel_warm
	@touch $@

# The optimal-control NLP as a compiled library (nrv_design/ocp_build.py: CasADi's generated C,
# gcc -O1, ~1.5-3 min once; nrv_design/__pycache__/ocp): again when the model or the data change.
# Without a C compiler it says so and the solves stay on CasADi's virtual machine.
$(OCP_STAMP): $(WS_STAMP) nrv_design/ocp.py nrv_design/ocp_model.py nrv_design/ocp_library.py nrv_design/ocp_build.py $(wildcard nrv_sim/data/*.yaml nrv_sim/data/*.csv)
	@$(IN_ENV) python -m nrv_design.ocp_build
	@touch $@

setup: $(WS_STAMP) $(TOOLS_STAMP) $(KERNEL_STAMP) $(OCP_STAMP)  ## venv + colcon build (+ ros2-tools) + kernel cache + OCP library, when needed
	@echo "setup: up to date ($(VENV), $(WS)/install)"

# --- jobs -----------------------------------------------------------------------------------
run: $(WS_STAMP) $(TOOLS_STAMP) $(KERNEL_STAMP)
	@$(IN_ENV) nrv fly $(ARGS)

test: $(WS_STAMP) $(TOOLS_STAMP) $(KERNEL_STAMP) $(OCP_STAMP)
	@$(IN_ENV) python -m pytest tests -q --durations=25 $(ARGS)

bench: $(WS_STAMP) $(KERNEL_STAMP) $(OCP_STAMP)
	@$(IN_ENV) shopt -s nullglob; files=(bench/*.py); \
	  if [ $${#files[@]} -eq 0 ]; then echo "bench: no bench/*.py yet"; exit 0; fi; \
	  failed=(); for f in "$${files[@]}"; do \
	    echo "=== $$f"; python "$$f" $(ARGS) || failed+=("$$f"); \
	  done; \
	  if [ $${#failed[@]} -gt 0 ]; then echo "bench: FAILED: $${failed[*]}"; exit 1; fi

design: $(WS_STAMP) $(KERNEL_STAMP) $(OCP_STAMP)
	@$(IN_ENV) python -m nrv_design.optimize $(ARGS)

# The deterministic numbers README.md and docs/*.md quote (paper cases, 300 kft row, Table 2/3,
# basins, certified design): nrv_design/tools/docnumbers.py writes docs/generated/numbers.json and
# the docs' <!-- numbers:NAME --> blocks; tests/test_docs_numbers.py holds the docs to the file.
docs-figures: $(WS_STAMP) $(KERNEL_STAMP) $(OCP_STAMP)
	@$(IN_ENV) python -m nrv_design.tools.docnumbers $(ARGS)

# --- cleaning -------------------------------------------------------------------------------
clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log .pytest_cache *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
