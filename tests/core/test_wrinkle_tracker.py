"""The nearest-point tracker of a wrinkle line (core.wrinkles.erosion.NearestTracker).

The root search of the aligned cut evaluates the line field at points that move a little along fixed
sides between calls; the tracker gives the 3 nearest line points a k-d tree query gives, querying
again only the rows that may have changed. These tests move points by small, large and random
steps, with ties (points as far from two line samples), and compare with the query itself.
"""

import numpy as np

from headaging_addon.core.wrinkles.erosion import Polyline


def _line():
    t = np.linspace(0.0, 1.0, 41)
    return Polyline(np.stack([30.0 * t, 4.0 * np.sin(3.0 * t), 0.5 * t * t], axis=1))


def test_tracked_nearest_points_are_the_querys_over_moves_of_every_size():
    line = _line()
    rng = np.random.default_rng(5)
    X = line.P[rng.integers(0, len(line.P), 500)] + rng.normal(scale=2.0, size=(500, 3))
    track = line.tracker()
    for step in (0.0, 1e-4, 0.01, 0.2, 3.0, 1e-3, 0.0):
        X = X + rng.normal(scale=step, size=X.shape)
        near = track(X)
        assert np.array_equal(near, line.tree.query(X, k=3)[1])
    # the field evaluated with them: the same values as without
    assert all(np.array_equal(a, b) for a, b in zip(line.closest(X, track(X)), line.closest(X)))


def test_tracked_rows_skip_the_query_only_while_they_cannot_change():
    line = _line()
    X = line.P[5:25] + np.array([0.0, 1.5, 0.0])
    track = line.tracker()
    track(X)
    calls = []
    tree = line.tree

    class Counting:
        def query(self, Y, k):
            calls.append(len(Y))
            return tree.query(Y, k=k)

    line.tree = Counting()
    try:
        assert np.array_equal(track(X + 1e-7), tree.query(X + 1e-7, k=3)[1])
        assert not calls  # a tiny move: no query
        assert np.array_equal(track(X + 5.0), tree.query(X + 5.0, k=3)[1])
        assert calls and calls[0] == len(X)  # a large move: every row again
    finally:
        line.tree = tree


def test_ties_among_the_nearest_points_take_the_querys_order():
    line = Polyline(np.array([[float(i), 0.0, 0.0] for i in range(8)]))
    X = np.array([[i + 0.5, 1.0, 0.0] for i in range(7)])  # as far from samples i and i + 1
    track = line.tracker()
    for _ in range(3):
        assert np.array_equal(track(X), line.tree.query(X, k=3)[1])
