"""Triangulations of many convex polygons at once with the largest smallest angle (:mod:`.cutgrade`).

The rule is :func:`.cutfix._triangulate`'s, run for every polygon of one corner count together:
dynamic programming over the chords ``(i, j)`` of the corners in order, the triangle ``(i, m, j)``
taken for the largest smallest angle of it and the best triangulations of ``(i, m)`` and ``(m, j)``
(the first ``m`` on ties), no triangle with its three corners on one straight run of sides. The
runs are those of :func:`.cutpoly._no_flat_triangles`: a side starts a new run where the boundary
bends (the cross product of the sides at a corner above ``1e-9`` of their lengths' product).
"""

from __future__ import annotations

import functools

import numpy as np

from ..errors import MeshError
from ..mesh import cross_columns
from .faces import corner_angles


def no_flat_triangulations(P):
    """(m, k - 2, 3) corner places of the triangulations of the convex polygons ``P`` (m, k, 3): the
    largest smallest angle, no triangle with its corners on one straight run of sides; each
    polygon's triangles sorted (as :func:`.cutfix._triangulate` returns them)."""
    m, k = P.shape[0], P.shape[1]
    if k == 3:
        return np.broadcast_to(np.arange(3), (m, 1, 3)).copy()
    on = _run_bits(P)
    tri, at_r, at_m = _chords(k)
    Pt = np.ascontiguousarray(P[:, tri.reshape(-1)].reshape(m, -1, 3, 3).transpose(3, 2, 1, 0))
    quality = corner_angles(Pt.reshape(3, 3, -1)).min(axis=1).reshape(len(tri), m).T  # (m, t)
    best = np.full((m, k, k), np.inf)  # best[:, i, j]: of the chord (i, j); (a side: no limit)
    choice = np.full((m, k, k), -1, np.int64)
    for span in range(2, k):
        i = np.arange(k - span)[:, None]
        j, mid = i + span, at_m[span]  # (c, 1), (c, span - 1)
        q = np.minimum(np.minimum(quality[:, at_r[span]], best[:, i, mid]), best[:, mid, j])
        q = np.where((on[:, i] & on[:, j] & on[:, mid]) != 0, -1.0, q)
        arg = np.argmax(q, axis=2)  # (the first of the largest)
        top = q.max(axis=2)
        best[:, i[:, 0], j[:, 0]] = top
        choice[:, i[:, 0], j[:, 0]] = np.where(top > -1.0, arg + i.T + 1, -1)
    return _collect(choice, m, k)


def _collect(choice, m, k):
    """The triangles ``(i, choice[i, j], j)`` of every polygon's triangulation from the chord
    ``(0, k - 1)`` down: (m, k - 2, 3), each polygon's sorted."""
    out = []
    p, i, j = np.arange(m), np.zeros(m, np.int64), np.full(m, k - 1)
    while len(p):
        mid = choice[p, i, j]
        if (mid < 0).any():
            raise MeshError("a piece of the transition ring cannot be triangulated (degenerate)")
        out.append(np.stack([p, i, mid, j], axis=1))
        left, right = mid - i > 1, j - mid > 1
        p, i, j = (
            np.concatenate([p[left], p[right]]),
            np.concatenate([i[left], mid[right]]),
            np.concatenate([mid[left], j[right]]),
        )
    T = np.concatenate(out)
    T = T[np.lexsort((T[:, 3], T[:, 2], T[:, 1], T[:, 0]))]
    return T[:, 1:].reshape(m, k - 2, 3)


def _run_bits(P):
    """(m, k) int64: per corner, the bits of the straight runs of sides it lies on (the run of the side
    from it and of the side into it)."""
    k = P.shape[1]
    nxt, prv = (np.arange(k) + 1) % k, (np.arange(k) - 1) % k
    X = [P[:, :, j] for j in range(3)]  # side c: from corner c to corner c + 1; the one before it
    d = [x[:, nxt] - x for x in X]
    before = [v[:, prv] for v in d]
    c = cross_columns(before, d)
    turn = np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    lb = np.sqrt(before[0] * before[0] + before[1] * before[1] + before[2] * before[2])
    ld = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    side = np.cumsum(turn > 1e-9 * lb * ld, axis=1)
    side = np.where(side == 0, side[:, -1:], side)
    bit = np.left_shift(np.int64(1), side.astype(np.int64))
    return bit | bit[:, prv]


@functools.lru_cache(maxsize=64)
def _chords(k):
    """Every triangle ``(i, m, j)``, i < m < j, of a k-gon (t, 3), and per span ``s = j - i``: the rows
    (k - s, s - 1) of the triangles ``(i, i + 1 .. j - 1, j)``, i = 0 .. k - s - 1, and those ``m``."""
    tri = [(i, m, j) for i in range(k) for m in range(i + 1, k) for j in range(m + 1, k)]
    row = {t: r for r, t in enumerate(tri)}
    at_r, at_m = {}, {}
    for s in range(2, k):
        at_m[s] = np.array([[i + d for d in range(1, s)] for i in range(k - s)], np.int64)
        at_r[s] = np.array([[row[(i, i + d, i + s)] for d in range(1, s)] for i in range(k - s)], np.int64)
    return np.array(tri, np.int64), at_r, at_m
