"""Fixtures shared by the Blender-layer tests (the suite imports test modules with
``--import-mode=importlib``, so shared helpers live here rather than in an importable module)."""

import numpy as np
import pytest


def _far_from_path(V, path_points, distance):
    """(n,) bool: vertices ``V`` (n, 3) farther than ``distance`` from the polyline through
    ``path_points`` (k, 3), by brute force over its segments (independent of the core's search)."""
    V = np.asarray(V, dtype=np.float64)
    P = np.asarray(path_points, dtype=np.float64)
    d = np.full(len(V), np.inf)
    for a, b in zip(P[:-1], P[1:]):
        ab = b - a
        t = np.clip(((V - a) @ ab) / (ab @ ab), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(V - (a + t[:, None] * ab), axis=1))
    return d > distance


@pytest.fixture
def far_from_path():
    """The function ``far_from_path(V, path_points, distance) -> (n,) bool``."""
    return _far_from_path
