# One entry point for people and CI.  `make test` and `make demo` set everything up
# themselves on a fresh machine: a virtualenv in .venv with the pinned requirements.
SHELL := /bin/bash
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.requirements-installed
PKGS   := robot_models ros_plumbing pose_control hw_bridge stack_bringup fivebar_control hexapod_control
empty :=
space := $(empty) $(empty)
export PYTHONPATH := $(subst $(space),:,$(addprefix $(CURDIR)/src/,$(PKGS)))
# DDS discovery never leaves this machine unless the user asks for it (README).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_DOMAIN_ID ?= 42

CONTROLLER ?= computed_torque
ROBOT      ?= fivebar
MODE       ?= lockstep
DURATION   ?= 19
OUT        ?= results

.PHONY: venv test demo demo-inprocess bench build clean

$(STAMP): requirements.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	@touch $(STAMP)

venv: $(STAMP)

## The whole test suite (what .ci/run calls).
test: $(STAMP)
	$(PY) -m pytest

## The ROS 2 stack (bridge with the emulated hardware + FK + trajectory + controller
## as separate processes) on the thesis trajectory; report in results/<robot>-<controller>.
demo: $(STAMP)
	$(PY) -m stack_bringup.bringup --robot $(ROBOT) --controller $(CONTROLLER) --mode $(MODE) \
	    --duration $(DURATION) --out $(OUT)/$(ROBOT)-$(CONTROLLER)

## The in-process closed-loop simulation of every controller, with hardware effects.
demo-inprocess: $(STAMP)
	$(PY) -m robot_models.simulate --robot $(ROBOT) --controller all --duration $(DURATION) \
	    --hardware-effects --out $(OUT)/$(ROBOT)-inprocess

## Benchmarks: print JSON figures (see docs/PERFORMANCE.md).
bench: $(STAMP)
	$(PY) benchmarks/bench_models.py --robot fivebar
	$(PY) benchmarks/bench_hexapod.py
	$(PY) benchmarks/bench_bridge.py
	$(PY) benchmarks/bench_stack.py --robot $(ROBOT)

## colcon workspace build (install/ is what `ros2 run` uses on a ROS 2 machine).
build: $(STAMP)
	source $(VENV)/bin/activate && colcon build --symlink-install

clean:
	rm -rf build install log results
