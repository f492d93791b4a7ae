# Every target sets up what it needs from nothing: the virtual environment in .venv/,
# the Python packages, and the Debian library that Open3D's wheel links against.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.eigengrad-installed

.PHONY: test demo reproduce benchmark clean system-deps blender-extension

test: $(STAMP)
	$(PY) -m pytest -q

demo: $(STAMP)
	$(VENV)/bin/eigengrad demo

reproduce: $(STAMP)
	$(PY) benchmarks/reproduce_paper.py

benchmark: $(STAMP)
	$(PY) benchmarks/speed.py

# dist/eigengrad-<version>-<platform>.zip for each platform Blender supports that scipy has
# wheels for; install one with Edit > Preferences > Get Extensions > Install from Disk.
blender-extension: $(STAMP)
	$(PY) blender_addon/build_extension.py

system-deps:
	@if ! ldconfig -p | grep -q 'libusb-1.0.so.0'; then \
		echo "installing libusb-1.0-0 (needed by Open3D)"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0; \
	fi

$(STAMP): pyproject.toml | system-deps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	touch $(STAMP)

clean:
	rm -rf $(VENV) build dist *.egg-info
