"""Shared fixtures. bpy must be imported before pymeshlab in one process (their bundled Embree
libraries clash the other way round), so it is imported here first when it is installed."""

import importlib.util

if importlib.util.find_spec("bpy") is not None:
    import bpy  # noqa: F401

import numpy as np
import pytest

from eigengrad import shapes


@pytest.fixture(scope="session")
def icosphere():
    """Unit icosphere with 2562 vertices: (vertices, faces)."""
    return shapes.icosphere(4)


@pytest.fixture(scope="session")
def small_icosphere():
    """Unit icosphere with 642 vertices: (vertices, faces)."""
    return shapes.icosphere(3)


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(12345)
