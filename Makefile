# Two commands for a newcomer: `make demo` and `make test`. Both set up .venv when it is missing.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# tf2_msgs (TFMessage) built from interfaces/tf2_msgs with PyPI's rosidl toolchain, into the venv
TF2_STAMP := $(VENV)/.tf2_msgs-built
TF2_BUILD := $(VENV)/.build/tf2_msgs
TF2_SOURCES := $(wildcard interfaces/tf2_msgs/*.txt interfaces/tf2_msgs/*.xml interfaces/tf2_msgs/msg/*)
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_PYTHON_CHECK_FIELDS ?= 1

.PHONY: setup demo test test-long lint bench clean system-deps

setup: $(STAMP) $(TF2_STAMP)

# open3d links libusb-1.0 at import time; it comes from Debian.
system-deps:
	@if ldconfig -p 2>/dev/null | grep -q libusb-1.0.so.0; then :; \
	elif [ "$$(id -u)" = "0" ]; then \
	  echo "installing Debian package libusb-1.0-0 (needed by open3d)"; \
	  (apt-get install -y -qq libusb-1.0-0 >/dev/null 2>&1 || \
	   (apt-get update -qq && apt-get install -y -qq libusb-1.0-0)) || \
	  { echo "error: could not install libusb-1.0-0"; exit 1; }; \
	else \
	  echo "error: open3d needs libusb-1.0-0; run: sudo apt-get install -y libusb-1.0-0"; exit 1; \
	fi

$(STAMP): requirements.txt constraints.txt setup.py setup.cfg package.xml | system-deps
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found (Python 3.11 is the target; 3.12 works: make PYTHON=python3.12)"; exit 1; }
	@[ -x $(PY) ] || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q pip==26.3 setuptools==80.9.0 wheel==0.45.1
	$(PY) -m pip install -q -r requirements.txt -c constraints.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	@touch $(STAMP)

# The venv is the ament prefix the ROS wheels install into; the interface package goes there too.
# The log stays in $(TF2_BUILD)/build.log; it is printed when a step fails.
$(TF2_STAMP): $(STAMP) $(TF2_SOURCES)
	@command -v cmake >/dev/null && command -v cc >/dev/null && command -v c++ >/dev/null || \
	  { echo "error: building tf2_msgs needs cmake, gcc and g++ (apt-get install cmake gcc g++)"; exit 1; }
	@echo "building tf2_msgs (TFMessage) into $(VENV) (about a minute)"
	@rm -rf $(TF2_BUILD) && mkdir -p $(TF2_BUILD)
	@V=$(abspath $(VENV)); export PATH=$$V/bin:$$PATH AMENT_PREFIX_PATH=$$V; \
	  gen=$$(command -v ninja >/dev/null && echo Ninja || echo "Unix Makefiles"); \
	  { cmake -G "$$gen" -S interfaces/tf2_msgs -B $(TF2_BUILD) -DCMAKE_PREFIX_PATH=$$V \
	      -DCMAKE_INSTALL_PREFIX=$$V -DPython3_EXECUTABLE=$$V/bin/python \
	      -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF && \
	    cmake --build $(TF2_BUILD) -j $$(nproc) && cmake --install $(TF2_BUILD); } \
	  >$(TF2_BUILD)/build.log 2>&1 || \
	  { tail -40 $(TF2_BUILD)/build.log; echo "error: building tf2_msgs failed (log: $(TF2_BUILD)/build.log)"; exit 1; }
	@$(PY) -c "from tf2_msgs.msg import TFMessage" || { echo "error: tf2_msgs built but does not import"; exit 1; }
	@touch $(TF2_STAMP)

demo: setup
	$(VENV)/bin/gamma-loc demo --out demo_out

test: setup
	$(PY) -m pytest

# Long soak and fuzz runs, kept out of every CI run.
test-long: setup
	$(PY) -m pytest -m long

lint: setup
	$(VENV)/bin/ruff check .

bench: setup
	$(VENV)/bin/gamma-loc bench

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
