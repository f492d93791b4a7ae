"""Every docstring example of the installed package runs and checks what it shows.

One test per module of ``eigengrad`` (``core/`` and ``core/solvers/``); the adapters that need
host libraries (PyMeshLab, Open3D) are left to their own tests.
"""

import contextlib
import doctest
import importlib
import pkgutil

import numpy as np
import pytest

import eigengrad

# Adapters whose import needs a host library; their own test files cover them.
SKIPPED = ("eigengrad.meshlab_filter", "eigengrad.open3d_ext")
# Modules whose examples need an optional library, by the library they need.
NEEDS = {}
OPTIONFLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _printing():
    """numpy >= 2 shows a scalar as ``np.float64(3.0)``; the examples are written as numpy 1
    prints it (``3.0``), and numpy 2's legacy printing mode reads them the same way."""
    if int(np.__version__.split(".")[0]) >= 2:
        return np.printoptions(legacy="1.25")
    return contextlib.nullcontext()


def _module_names():
    names = []
    for info in pkgutil.walk_packages(eigengrad.__path__, "eigengrad."):
        if info.name.startswith(SKIPPED):
            continue
        names.append(info.name)
    return ["eigengrad"] + sorted(names)


MODULES = _module_names()


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    for library in NEEDS.get(name, ()):
        pytest.importorskip(library)
    module = importlib.import_module(name)
    with _printing():
        result = doctest.testmod(module, optionflags=OPTIONFLAGS)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {name} failed"


def test_examples_exist():
    """The package has examples at all, so the tests above cannot pass on empty docstrings."""
    attempted = 0
    for name in MODULES:
        module = importlib.import_module(name)
        finder = doctest.DocTestFinder()
        attempted += sum(len(test.examples) for test in finder.find(module, name))
    assert attempted > 0
