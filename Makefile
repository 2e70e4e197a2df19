# The whole set-up is `make demo` and `make test`; both create ./.venv when missing.
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
# the machine's pip configuration names local indexes that may be missing: drop those warnings, keep the rest
PIPQUIET := 2>&1 | { grep -v '^WARNING: Location .* is ignored' || true; }
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PACKAGES := smc_msgs_py smc_plant_sim smc_control
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export PYTHONDONTWRITEBYTECODE = 1
# numba's compiled kernels, cached once per checkout and version of their sources (smc_plant_sim/kernel_cache.py: <dir>/src-<hash>)
export NUMBA_CACHE_DIR ?= $(CURDIR)/$(VENV)/numba_cache

.PHONY: venv demo test check lint bench clean

venv: $(STAMP)

# smc_control/launch: the folder's time changes when a launch file is added (each is linked into the venv)
$(STAMP): Makefile requirements.txt smc_msgs_py/setup.py smc_plant_sim/setup.py smc_control/setup.py smc_control/launch
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt $(PIPQUIET)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
		-e ./smc_msgs_py -e ./smc_plant_sim -e ./smc_control $(PIPQUIET)
	@# setup.cfg puts executables where `ros2 run` looks ($$prefix/lib/<pkg>); expose `smc` on PATH too
	ln -sf ../lib/smc_control/smc $(VENV)/bin/smc
	@# editable installs skip setup.py's data_files: link them (ament index marker, package.xml, launch files), so
	@# that the venv is a ROS prefix (AMENT_PREFIX_PATH=$(VENV): ament_index_python, `ros2 run`, `ros2 launch`)
	for pkg in $(PACKAGES); do \
		mkdir -p $(VENV)/share/ament_index/resource_index/packages $(VENV)/share/$$pkg && \
		ln -sf $(CURDIR)/$$pkg/resource/$$pkg $(VENV)/share/ament_index/resource_index/packages/$$pkg && \
		ln -sf $(CURDIR)/$$pkg/package.xml $(VENV)/share/$$pkg/package.xml; \
	done
	@# the launch files and the names they read (names.json) linked one by one into a real folder: `ros2 launch PKG
	@# FILE` finds FILE with os.walk, which does not enter a linked folder
	if [ -L $(VENV)/share/smc_control/launch ]; then rm $(VENV)/share/smc_control/launch; fi
	mkdir -p $(VENV)/share/smc_control/launch
	ln -sf $(CURDIR)/smc_control/launch/*.launch.py $(CURDIR)/smc_control/launch/names.json \
		$(VENV)/share/smc_control/launch/
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/smc demo

# every test, in three steps: those that start no ROS process on CHECK_WORKERS pytest-xdist workers (none is
# real-time); those that start ROS processes but assert nothing the loop's timing can change (tests/conftest.py,
# NOT_REAL_TIME) on CHECK_WORKERS; then the real-time ones on TEST_WORKERS (serial by default: beside other work on
# 2 cores, the real-time tests flaked more on 2 workers). The tests of a module sharing a module-scoped bench stay on
# one worker (conftest.py). docs/timing.md, "The test suite's wall time"
TEST_WORKERS ?= 1
CHECK_WORKERS ?= 2
XDIST = $(if $(filter-out 1,$(1)),-n $(1) --dist loadgroup)
test: $(STAMP)
	SMC_FAST_TIER=1 $(PY) -m pytest -q $(call XDIST,$(CHECK_WORKERS)) tests
	SMC_ROS_TIER=parallel $(PY) -m pytest -q $(call XDIST,$(CHECK_WORKERS)) tests
	SMC_ROS_TIER=serial $(PY) -m pytest -q $(call XDIST,$(TEST_WORKERS)) tests

# the edit loop's tier: every test that starts no ROS process (tests/conftest.py marks the others `ros`), on two
# workers (no real-time test among them), then ruff and mypy
check: $(STAMP)
	SMC_FAST_TIER=1 $(PY) -m pytest -q $(call XDIST,$(CHECK_WORKERS)) tests
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

# the offline simulator's speed and the nodes' per-step cost (figures: docs/timing.md)
bench: $(STAMP)
	$(PY) bench/sim_speed.py
	$(PY) bench/step_cost.py

clean:
	rm -rf $(VENV) ros2_ws/build ros2_ws/install ros2_ws/log
