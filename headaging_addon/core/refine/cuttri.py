"""Triangulations of many convex polygons at once with the largest smallest angle (:mod:`.cutgrade`).

The rule is :func:`.cutfix._triangulate`'s, run for every polygon of one corner count together:
dynamic programming over the chords ``(i, j)`` of the corners in order, the triangle ``(i, m, j)``
taken for the largest smallest angle of it and the best triangulations of ``(i, m)`` and ``(m, j)``
(the first ``m`` on ties), no triangle with its three corners on one straight run of sides. The
runs: a side starts a new run where the boundary
bends (the cross product of the sides at a corner above ``1e-9`` of their lengths' product).
"""

from __future__ import annotations

import functools

import numpy as np

from ..errors import MeshError
from ..mesh import cross_columns
from .faces import corner_angles


def no_flat_triangulations(P, pn):
    """Corner places of the triangulations of the convex polygons ``P`` (m, w, 3) of ``pn`` (m,) corners
    each (w >= pn; the places past a polygon's corners hold its corner 0): the largest smallest angle,
    no triangle with its corners on one straight run of sides; (m, w - 2, 3), each polygon's
    ``pn - 2`` triangles first and sorted (as :func:`.cutfix._triangulate` returns them), -1 after."""
    m, w = P.shape[0], P.shape[1]
    if w == 3:
        return np.broadcast_to(np.arange(3), (m, 1, 3)).copy()
    on = _run_bits(P, pn)
    tri, at_r, at_m = _chords(w)
    Pt = np.ascontiguousarray(P[:, tri.reshape(-1)].reshape(m, -1, 3, 3).transpose(3, 2, 1, 0))
    quality = corner_angles(Pt.reshape(3, 3, -1)).min(axis=1).reshape(len(tri), m).T  # (m, t)
    if w == 4 and (pn == 4).all():
        return _quads(quality, on)
    best = np.full((m, w, w), np.inf)  # best[:, i, j]: of the chord (i, j); (a side: no limit)
    choice = np.full((m, w, w), -1, np.int64)
    top_span = int(pn.max())  # (chords no polygon has are not looked at)
    for span in range(2, top_span):
        i = np.arange(top_span - span)[:, None]
        j, mid = i + span, at_m[span][: top_span - span]  # (c, 1), (c, span - 1)
        q = np.minimum(
            np.minimum(quality[:, at_r[span][: top_span - span]], best[:, i, mid]), best[:, mid, j]
        )
        q = np.where((on[:, i] & on[:, j] & on[:, mid]) != 0, -1.0, q)
        arg = np.argmax(q, axis=2)  # (the first of the largest)
        top = q.max(axis=2)
        best[:, i[:, 0], j[:, 0]] = top
        choice[:, i[:, 0], j[:, 0]] = np.where(top > -1.0, arg + i.T + 1, -1)
    return _collect(choice, pn, w)


def _quads(quality, on):
    """The dynamic programme of :func:`no_flat_triangulations` on quads (``w = pn = 4``), in closed form:
    ``quality`` (m, 4) the smallest angles of the triangles (0,1,2), (0,1,3), (0,2,3), (1,2,3), ``on``
    (m, 4) the corners' run bits; (m, 2, 3) the two triangles of the diagonal (1, 3) or (0, 2)."""
    b02 = np.where((on[:, 0] & on[:, 2] & on[:, 1]) != 0, -1.0, quality[:, 0])  # best of chord (0, 2)
    b13 = np.where((on[:, 1] & on[:, 3] & on[:, 2]) != 0, -1.0, quality[:, 3])  # and of (1, 3)
    q = np.stack([np.minimum(quality[:, 1], b13), np.minimum(quality[:, 2], b02)], axis=1)
    q = np.where((on[:, :1] & on[:, 3:] & on[:, 1:3]) != 0, -1.0, q)
    second = np.argmax(q, axis=1) == 1  # (the first of the largest: the diagonal (1, 3) on ties)
    if not ((q.max(axis=1) > -1.0) & (np.where(second, b02, b13) > -1.0)).all():
        raise MeshError("a piece of the transition ring cannot be triangulated (degenerate)")
    return np.where(second[:, None, None], _QUAD_SPLITS[1], _QUAD_SPLITS[0])


_QUAD_SPLITS = np.array([[[0, 1, 3], [1, 2, 3]], [[0, 1, 2], [0, 2, 3]]], np.int64)


def _collect(choice, pn, w):
    """The triangles ``(i, choice[i, j], j)`` of every polygon's triangulation from the chord
    ``(0, pn - 1)`` down: (m, w - 2, 3), each polygon's sorted, -1 after its ``pn - 2``."""
    m = len(pn)
    out = []
    p, i, j = np.arange(m), np.zeros(m, np.int64), pn - 1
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
    slot = np.arange(len(T)) - np.repeat(np.cumsum(pn - 2) - (pn - 2), pn - 2)
    res = np.full((m, w - 2, 3), -1, np.int64)
    res[T[:, 0], slot] = T[:, 1:]
    return res


def _run_bits(P, pn):
    """(m, w) int64: per corner of the polygons ``P`` (``pn`` corners each), the bits of the straight
    runs of sides it lies on (the run of the side from it and of the side into it)."""
    w = P.shape[1]
    c_ = np.arange(w)[None, :]
    nxt = np.where(c_ + 1 < pn[:, None], c_ + 1, 0)
    prv = np.where(c_ > 0, c_ - 1, (pn - 1)[:, None])
    rows = np.arange(len(P))[:, None]
    X = [P[:, :, j] for j in range(3)]  # side c: from corner c to corner c + 1; the one before it
    d = [x[rows, nxt] - x for x in X]
    before = [v[rows, prv] for v in d]
    c = cross_columns(before, d)
    turn = np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    lb = np.sqrt(before[0] * before[0] + before[1] * before[1] + before[2] * before[2])
    ld = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    bend = (turn > 1e-9 * lb * ld) & (c_ < pn[:, None])
    side = np.cumsum(bend, axis=1)
    side = np.where(side == 0, side[:, -1:], side)
    bit = np.left_shift(np.int64(1), side.astype(np.int64))
    return bit | bit[rows, prv]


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
