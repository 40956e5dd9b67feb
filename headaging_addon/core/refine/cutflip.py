"""Edge flips that raise the smallest angles of a cut refinement (:mod:`.cut`), keeping its rows.

Cutting a triangle along one family of level lines and then along another leaves wedges: a slab
between two close rows is split along a diagonal into two long thin triangles, and the later cuts
keep their sharp tips. Flipping the diagonal of two triangles that lie in one initial triangle (so
in one plane: the flip changes no position and no corner weight) replaces them by the other pair
when its smallest angle is larger (Lawson's flip, which on a plane ends at the triangulation with
the largest smallest angle; Lawson 1977, "Software for C1 surface interpolation"). Never flipped:
an edge along a level line of a constraining field (both ends on the same line: a row must stay
a chain of edges), an edge between two initial triangles (base edges and quad diagonals), an edge
of a transition face. Rounds of simultaneous flips (each triangle in at most one: an edge flips
when it is the best of both its triangles) until none gains; deterministic.
"""

from __future__ import annotations

from itertools import chain

import numpy as np

from ..arrays import sorted_places, unique_inverse
from .faces import corner_angles

MAX_ROUNDS = 6
FLIP_BELOW = np.radians(20.0)  # only pairs holding an angle below this are looked at
GAIN = 1e-9  # radians a flip must gain


def _labels(work, verts):
    """(k, 4) int64 codes of the constraining lines each vertex of ``verts`` (sorted, distinct) lies on
    (the first 4 of each; -1: none)."""
    out = np.full((len(verts), 4), -1, np.int64)
    labels = work.labels
    if not labels or not len(verts):
        return out
    ids = np.fromiter(labels.keys(), np.int64, len(labels))
    count = np.fromiter(map(len, labels.values()), np.int64, len(labels))
    flat = np.fromiter(
        chain.from_iterable(chain.from_iterable(labels.values())), np.int64, 2 * int(count.sum())
    )
    codes = flat[0::2] * 1_000_003 + flat[1::2]
    owner = np.repeat(np.arange(len(ids)), count)
    slot = np.arange(len(codes)) - np.repeat(np.cumsum(count) - count, count)
    pos, hit = sorted_places(verts, ids)
    use = hit[owner] & (slot < 4)
    out[pos[owner[use]], slot[use]] = codes[use]
    return out


def _min_angle(P):
    """Smallest angle (radians) of triangles with corners ``P`` (m, 3, 3)."""
    return corner_angles(np.ascontiguousarray(P.transpose(2, 1, 0))).min(axis=1)


def improve_angles(work):
    """Flip edges inside initial triangles while the smallest angle of the pair grows (module notes)."""
    tris = np.flatnonzero(work.alive & (work.tinit >= 0))
    if len(tris) < 2:
        return
    verts, inv = unique_inverse(work.tv[tris].reshape(-1))
    X = work.X(verts)
    L = _labels(work, verts)
    tv = inv.reshape(-1, 3)  # local vertex ids
    init = work.tinit[tris]
    tri_min = work.tmin[tris]  # kept up to date: a flip sets its two triangles' values
    unknown = np.flatnonzero(np.isnan(tri_min))
    tri_min[unknown] = _min_angle(X[tv[unknown]])
    active, scope, order = np.ones(len(tv), bool), None, None
    uses = (tv.reshape(-1), np.repeat(np.arange(len(tv)), 3))  # (vertex, triangle): a superset after flips
    for _ in range(MAX_ROUNDS):
        out = _flip_round(work, tris, tv, init, X, L, tri_min, scope, active, order)
        if out is None:
            break
        active, (t1, t2, c, d), order = out
        uses = (np.concatenate([uses[0], c, d]), np.concatenate([uses[1], t2, t1]))  # (c, d: now in both)
        scope = None if 4 * np.count_nonzero(active) > len(tv) else _around(active, tv, uses, len(X))
    work.tv[tris] = verts[tv]
    work.tmin[tris] = tri_min


def _around(active, tv, uses, nv):
    """(s,) sorted: the triangles sharing a vertex with an ``active`` one (``uses``: (vertex, triangle)
    pairs, at least every use): every pair of triangles with an active one lies among them."""
    mark = np.zeros(nv, bool)
    mark[tv[active].reshape(-1)] = True
    near = np.zeros(len(tv), bool)
    near[uses[1][mark[uses[0]]]] = True
    return np.flatnonzero(near)


def _sort_halves(key, order):
    """``np.argsort(key, kind="stable")`` of the half-edge keys (3m,), from the previous round's
    ``order`` when given (the keys of the triangles not flipped are the same: nearly sorted already)."""
    if order is not None:
        o = order[np.argsort(key[order], kind="stable")]
        k = key[o]
        eq = k[1:] == k[:-1]
        if not (eq[1:] & eq[:-1]).any():  # runs of at most two: each pair in half-edge order
            i = np.flatnonzero(eq & (o[1:] < o[:-1]))
            o[i], o[i + 1] = o[i + 1], o[i]
            return o
    return np.argsort(key, kind="stable")


def _flip_round(work, tris, tv, init, X, L, tri_min, scope, active, order=None):
    """One round of simultaneous flips (``tri_min`` (m,): each triangle's smallest angle, updated).
    Only pairs with an ``active`` (m,) triangle are looked at: one flipped or in a pair that gained in
    the round before (any other pair is as it was then, and did not gain); they are found among the
    triangles ``scope`` (sorted ids, all of them when None; :func:`_around`). ``order``: the
    half-edges' order by key after the last round over all triangles (:func:`_sort_halves`). Returns
    ``(active, flips, order)`` for the next round (``flips``: the flipped pairs ``(t1, t2, c, d)``,
    ``c``, ``d`` the ends of their new diagonals; ``order`` None after a round over a scope), or None
    when no edge flipped."""
    m = len(tv)
    sub = tv if scope is None else tv[scope]
    a = sub.reshape(-1)
    b = sub[:, [1, 2, 0]].reshape(-1)
    nv = len(X)
    key = np.minimum(a, b) * nv + np.maximum(a, b)
    key += np.repeat(init if scope is None else init[scope], 3) * (nv * nv)  # pairs in one initial triangle
    if scope is None:
        order = _sort_halves(key, order)
        ks = key[order]
        pair = np.flatnonzero(ks[1:] == ks[:-1])
        h1, h2 = order[pair], order[pair + 1]  # the two half-edges of each inner edge
    else:  # (half-edge ids ascending: the stable sort keeps each pair in half-edge order)
        half = (3 * scope[:, None] + np.arange(3)).reshape(-1)
        local = np.argsort(key, kind="stable")
        ks = key[local]
        pair = np.flatnonzero(ks[1:] == ks[:-1])
        h1, h2, order = half[local[pair]], half[local[pair + 1]], None
    t1, t2 = h1 // 3, h2 // 3
    look = ((tri_min[t1] < FLIP_BELOW) | (tri_min[t2] < FLIP_BELOW)) & (active[t1] | active[t2])
    h1, h2, t1, t2 = h1[look], h2[look], t1[look], t2[look]
    s1, s2 = h1 % 3, h2 % 3
    p, q = tv[t1, s1], tv[t1, (s1 + 1) % 3]
    c = tv[t1, (s1 + 2) % 3]
    d = tv[t2, (s2 + 2) % 3]
    # the flip is valid only for a convex pair: both new triangles turn the way the old one did
    Xp, Xq, Xc, Xd = X[p], X[q], X[c], X[d]
    ref = np.cross(Xq - Xp, Xc - Xp)
    ok = (np.einsum("ij,ij->i", np.cross(Xp - Xc, Xd - Xc), ref) > 0) & (
        np.einsum("ij,ij->i", np.cross(Xq - Xd, Xc - Xd), ref) > 0
    )
    e = np.flatnonzero(ok & (c != d))
    lp, lq = L[p[e]], L[q[e]]
    fixed = ((lp[:, :, None] == lq[:, None, :]) & (lp[:, :, None] >= 0)).any(axis=(1, 2))
    e = e[~fixed]  # the pairs that may flip
    n1, n2 = np.stack([c[e], p[e], d[e]], axis=1), np.stack([d[e], q[e], c[e]], axis=1)
    both = _min_angle(X[np.concatenate([n1, n2])])
    new1, new2 = both[: len(e)], both[len(e) :]
    gain = np.full(len(h1), -np.inf)
    gain[e] = np.minimum(new1, new2) - np.minimum(tri_min[t1[e]], tri_min[t2[e]])
    cand = np.flatnonzero(gain > GAIN)
    if not len(cand):
        return None
    # an edge flips when it gains most in both its triangles (ties: the lower edge number)
    best = np.full(m, -np.inf)
    np.maximum.at(best, t1[cand], gain[cand])
    np.maximum.at(best, t2[cand], gain[cand])
    top = cand[(gain[cand] == best[t1[cand]]) & (gain[cand] == best[t2[cand]])]
    first = np.full(m, np.iinfo(np.int64).max)
    np.minimum.at(first, t1[top], top)
    np.minimum.at(first, t2[top], top)
    top = top[(first[t1[top]] == top) & (first[t2[top]] == top)]
    if not len(top):
        return None
    _apply_flips(work, tris, tv, t1[top], t2[top], p[top], q[top], c[top], d[top], s1[top], s2[top])
    at = np.searchsorted(e, top)
    tri_min[t1[top]], tri_min[t2[top]] = new1[at], new2[at]
    active = np.zeros(m, bool)
    active[t1[cand]] = active[t2[cand]] = True  # (the flipped ones among them)
    return active, (t1[top], t2[top], c[top], d[top]), order


def _apply_flips(work, tris, tv, t1, t2, p, q, c, d, s1, s2):
    """Replace triangles (p, q, c), (q, p, d) by (c, p, d), (d, q, c), with their corner weights."""
    g1, g2 = tris[t1], tris[t2]
    cw1, cw2 = work.tcw[g1], work.tcw[g2]
    r = np.arange(len(t1))
    w_p, w_q, w_c = cw1[r, s1], cw1[r, (s1 + 1) % 3], cw1[r, (s1 + 2) % 3]
    w_d = cw2[r, (s2 + 2) % 3]
    tv[t1] = np.stack([c, p, d], axis=1)
    tv[t2] = np.stack([d, q, c], axis=1)
    work.tcw[g1] = np.stack([w_c, w_p, w_d], axis=1)
    work.tcw[g2] = np.stack([w_d, w_q, w_c], axis=1)
