"""Sliding new vertices onto the level lines of a later field (a step of :mod:`.cut`).

A row passing close beside a vertex leaves a sliver (two crossings a hair apart, joined to a far
corner). A base vertex cannot move, so it is only snapped (the row is taken through it) within the
field's small ``snap``. A vertex an earlier, non-constraining field made (a cut across the line,
whose exact place does not matter) can move: along the edge it was cut on, to where the row crosses
that edge, when that is at most its ``slide`` limit away and at most ``ROOM`` of the way to the next
corner on that edge in the direction it moves (so it never reaches or passes another vertex there,
even one moving towards it in the same pass; the ``slide`` limit alone does not ensure that where
the field it was cut by changes fast, as near a line's end). Every polygon using it keeps its corners
(they all lie on either side of that edge, which stays straight); its position, fraction, carrier
parameter and corner weights (its own and those of every working polygon holding it) are recomputed
from the new fraction, exactly as a crossing made there would have them.
"""

from __future__ import annotations

import numpy as np

from .. import arrays
from .tables import _SHIFT

SLIDE = 0.45  # of the gap to the next level: how far (in phi) a movable vertex may be from a level
ROOM = 0.25  # of the way to the next corner along its edge: how far a vertex may slide towards it


def slide_onto(work, ids, phi, levels, gaps):
    """Move the movable new vertices among ``ids`` whose ``phi`` is within ``SLIDE * gaps`` of a level
    onto it (see the module notes); returns ``phi`` with theirs set to that level."""
    n = work.n
    new = np.flatnonzero(ids >= n)
    if not len(new) or len(levels) == 0:
        return phi
    j = ids[new] - n
    movable = work.slide[j] > 0
    new, j = new[movable], j[movable]
    at = np.clip(np.searchsorted(levels, phi[new]), 0, len(levels) - 1)
    lower = np.maximum(at - 1, 0)
    pick = np.where(np.abs(levels[lower] - phi[new]) < np.abs(levels[at] - phi[new]), lower, at)
    c = levels[pick]
    close = (np.abs(phi[new] - c) <= SLIDE * gaps[pick]) & (phi[new] != c)
    new, j, c = new[close], j[close], c[close]
    if not len(j):
        return phi
    lo, hi = work.par[j, 0], work.par[j, 1]
    A, B = work.X(lo), work.X(hi)
    pa, pb = np.asarray(work._phi(A), np.float64), np.asarray(work._phi(B), np.float64)
    ok = np.sign(pa - c) * np.sign(pb - c) < 0
    u, err = work._root(lo, hi, c, pa, np.where(ok, pb, pa + 1.0))  # (a dummy bracket where not ok)
    ok &= err <= 1e-3 * np.abs(pb - pa)
    shift = np.abs(u - work.u[j]) * np.linalg.norm(B - A, axis=1)
    ok &= (shift <= work.slide[j]) & (u > 0) & (u < 1)
    new, j, u, c = new[ok], j[ok], u[ok], c[ok]
    if not len(j):
        return phi
    q, s = _holders(work, j)
    ok = _in_room(work, j, u, q, s)
    new, j, u, c = new[ok], j[ok], u[ok], c[ok]
    if not len(j):
        return phi
    keep = arrays.in_sorted(work.pv[q, s], work.n + j)
    _move(work, j, u, q[keep], s[keep])
    phi = phi.copy()
    phi[new] = c
    return phi


def _holders(work, j):
    """The corners ``(polygon (c,), slot (c,))`` of the alive working polygons that are the new
    vertices ``j`` (sorted): those of the faces holding them (theirs, or both faces of their base edge)."""
    faces = [work.face[j]]
    on = np.flatnonzero(work.carrier[j, 0] >= 0)
    if len(on):
        keys = (work.carrier[j[on], 0] << _SHIFT) | work.carrier[j[on], 1]
        faces.append(work.nbh.faces_of_edges(keys)[1])
    faces = arrays.sorted_unique(np.concatenate(faces))
    poly = np.flatnonzero(work.palive & arrays.in_sorted(work.psrc, faces))
    q, s = np.nonzero(np.isin(work.pv[poly], work.n + j))
    return poly[q], s


def _in_room(work, j, u, q, s):
    """(len(j),) bool: whether moving each new vertex ``j`` (sorted) to fraction ``u`` of its parent
    edge keeps it within ``ROOM`` of the way to the nearest corner beside it on that edge (its
    neighbours in the polygons ``q`` at slots ``s`` that lie on the edge; else the edge's ends)."""
    which = np.searchsorted(j, work.pv[q, s] - work.n)
    pn = work.pn[q]
    below, above = np.zeros(len(j)), np.ones(len(j))
    lo, hi = work.par[j[which], 0], work.par[j[which], 1]
    A = work.X(lo)
    d = work.X(hi) - A
    dd = np.einsum("ij,ij->i", d, d)
    mine = work.u[j[which]]
    for step in (-1, 1):
        w = work.pv[q, (s + step) % pn]
        off = work.X(w) - A
        t = np.einsum("ij,ij->i", off, d) / dd
        along = np.linalg.norm(off - t[:, None] * d, axis=1) <= 1e-7 * np.sqrt(dd)
        np.maximum.at(below, which, np.where(along & (t < mine), t, 0.0))
        np.minimum.at(above, which, np.where(along & (t > mine), t, 1.0))
    now = work.u[j]
    return (u >= now - ROOM * (now - below)) & (u <= now + ROOM * (above - now))


def _move(work, j, u, q, s):
    """Put new vertices ``j`` (sorted) at fraction ``u`` of their parent edge; update what depends on
    it, the corner weights of the polygon corners ``(q, s)`` that are they included."""
    lo, hi = work.par[j, 0], work.par[j, 1]
    work.u[j] = u
    work.pos[j] = (1.0 - u)[:, None] * work.X(lo) + u[:, None] * work.X(hi)
    work.fcw[j] = (1.0 - u)[:, None] * work.fcw_lo[j] + u[:, None] * work.fcw_hi[j]
    work.cs[j] = work.cs_lo[j] + u * (work.cs_hi[j] - work.cs_lo[j])
    if not len(q):
        return
    jj = j[np.searchsorted(j, work.pv[q, s] - work.n)]
    src = work.psrc[q]
    fs, fv = work.fs, work.fv
    cw = work.fcw[jj].copy()  # a vertex inside a face: its weights there (the only face holding it)
    carried = work.carrier[jj, 0] >= 0
    if carried.any():  # on a base edge: its two ends' places in each holding face
        r = np.flatnonzero(carried)
        a, b, t = work.carrier[jj[r], 0], work.carrier[jj[r], 1], work.cs[jj[r]]
        f = src[r]
        size = fs[f + 1] - fs[f]
        corner = fv[fs[f, None] + np.minimum(np.arange(4), (size - 1)[:, None])]
        valid = np.arange(4) < size[:, None]
        w = np.where((corner == a[:, None]) & valid, (1.0 - t)[:, None], 0.0)
        w += np.where((corner == b[:, None]) & valid, t[:, None], 0.0)
        cw[r] = w
    work.pcw[q, s] = cw
