# Every target sets up what it needs from nothing: the virtual environment in .venv/,
# the Python packages, and the Debian library that Open3D's wheel links against.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.eigengrad-installed
# A second environment with the core's dependencies only (numpy >= 2, scipy, the file layer)
# and pytest: `pip install eigengrad` must work without Blender, PyMeshLab or Open3D.
CORE_VENV := .venv-core
CORE_PY := $(CORE_VENV)/bin/python
CORE_STAMP := $(CORE_VENV)/.eigengrad-installed
# The tests that need nothing beyond the core (the command line on files included).
CORE_TESTS := tests/test_bad_input.py tests/test_schema.py tests/test_validation.py tests/test_areas.py \
	tests/test_laplacian.py tests/test_shapes.py tests/test_links.py tests/test_baselines.py \
	tests/test_jacobi_set.py tests/test_isometric_reuse.py tests/test_pipeline.py tests/test_gradient.py \
	tests/test_scale.py tests/test_geometry_noise.py tests/test_mesh_gradient_frames.py tests/test_spectrum.py \
	tests/test_large_solvers.py tests/test_critical_points.py tests/test_docstrings.py tests/test_neighbors.py

.PHONY: test test-core lint demo reproduce benchmark clean system-deps blender-extension

test: $(STAMP) lint test-core
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check .

test-core: $(CORE_STAMP)
	$(CORE_PY) -m pytest -q -p no:cacheprovider $(CORE_TESTS)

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

$(CORE_STAMP): pyproject.toml
	test -x $(CORE_PY) || $(PYTHON) -m venv $(CORE_VENV)
	$(CORE_PY) -m pip install -q --upgrade pip
	$(CORE_PY) -m pip install -q "numpy>=2" "pytest>=7"
	$(CORE_PY) -m pip install -q -e .
	$(CORE_PY) -c "import importlib.util as u, sys; \
		extra = [m for m in ('pymeshlab', 'open3d', 'bpy', 'matplotlib') if u.find_spec(m)]; \
		sys.exit(f'the core environment must not hold {extra}' if extra else 0)"
	touch $(CORE_STAMP)

clean:
	rm -rf $(VENV) $(CORE_VENV) build dist *.egg-info
