# Two commands for a newcomer (see README): `make demo` and `make test`.
# Both create .venv from PyPI on first use. DDS discovery stays on this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42
PY := .venv/bin/python
PIP := .venv/bin/pip
DEPS := "ros-jazzy-rclpy[fastrtps]" ros-jazzy-common-interfaces numpy scipy pin pybullet \
	rosbags pyyaml matplotlib tqdm pytest hypothesis mcap mcap-ros2-support \
	colcon-core colcon-ros colcon-python-setup-py colcon-common-extensions ros-jazzy-ament-package
OUT ?= runs/demo-$(shell date +%Y%m%d-%H%M%S)
SCENARIO ?= box
SEED ?= 0

.PHONY: setup demo test bench clean

.venv/.installed: setup.py package.xml Makefile
	python3 -m venv .venv
	$(PIP) install -q --disable-pip-version-check $(DEPS) 2>&1 | grep -v "^WARNING: Location" || true
	$(PIP) install -q --disable-pip-version-check --no-deps -e . 2>&1 | grep -v "^WARNING: Location" || true
	$(PY) -c "import rclpy, pinocchio, pybullet, rosbags, numpy, scipy"
	touch $@

setup: .venv/.installed

demo: setup
	$(PY) -m hipbi_ros.demo --scenario $(SCENARIO) --seed $(SEED) --out $(OUT)

test: setup
	$(PY) -m pytest -q

clean:
	rm -rf .venv build install log
