# Two commands for a newcomer (see README): `make demo` and `make test`.
# Both create .venv from PyPI on first use. DDS discovery stays on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42
PY := .venv/bin/python
PIP := .venv/bin/pip
DEPS := "ros-jazzy-rclpy[fastrtps]" ros-jazzy-common-interfaces numpy numba scipy pin pybullet \
	rosbags pyyaml matplotlib tqdm pytest hypothesis mcap mcap-ros2-support \
	colcon-core colcon-ros colcon-python-setup-py colcon-common-extensions ros-jazzy-ament-package
OUT ?= runs/demo-$(shell date +%Y%m%d-%H%M%S)
SCENARIO ?= panda_dynamic
SEED ?= 0

.PHONY: setup demo test test-faults bench-peers perf clean

.venv/.installed: setup.py package.xml Makefile
	# iproute2 (ip netns) for the planner-on-another-host fault test; skipped if unavailable.
	command -v ip >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && apt-get update -qq && \
		apt-get install -y -qq iproute2 >/dev/null; } || true
	python3 -m venv .venv
	$(PIP) install -q --disable-pip-version-check $(DEPS) 2>&1 | grep -v "^WARNING: Location" || true
	$(PIP) install -q --disable-pip-version-check --no-deps -e . 2>&1 | grep -v "^WARNING: Location" || true
	$(PY) -c "import rclpy, pinocchio, pybullet, rosbags, numpy, numba, scipy"
	# Compile the Panda kernels once now (numba caches them), not on the first control tick.
	$(PY) -c "from hipbi_ros.core import fast; print('numba kernels ready in %.1f s' % fast.warm_up())"
	# The controller's tick kernels ahead of time (no numba, no LLVM in the controller: ~120 MB
	# less); optional: if it fails, the controller uses the JIT kernels.
	$(PY) -m hipbi_ros.core.fast.aot || true
	touch $@

setup: .venv/.installed

demo: setup
	$(PY) -m hipbi_ros.demo --scenario $(SCENARIO) --seed $(SEED) --out $(OUT)

test: setup
	$(PY) -m pytest -q

test-faults: setup
	$(PY) -m pytest -q test/test_core_safety.py test/test_fault_*.py

# Optional peers of hipbi-perf (fabrics needs numpy<2: its own venv; torch is the CPU build).
PEERS_PY := build/peers-venv/bin/python
build/peers-venv/.installed: bench-requirements.txt
	python3 -m venv build/peers-venv
	build/peers-venv/bin/pip install -q --disable-pip-version-check -r bench-requirements.txt 2>&1 | grep -v "^WARNING: Location" || true
	$(PEERS_PY) -c "import fabrics, pytorch_mppi, torch; assert torch.version.cuda is None"
	touch $@

bench-peers: build/peers-venv/.installed

perf: setup bench-peers
	$(PY) -m hipbi_ros.bench.perf --out runs/perf

clean:
	rm -rf .venv build install log
