"""The slab cut of :mod:`.cut` on convex polygons: every field cuts the pieces the earlier ones left.

The working set holds convex polygons (at first the initial triangles), each inside one initial
triangle: ``pv`` (m, w) vertex ids (-1 past ``pn``; w the most corners so far, at most K), ``psrc``
base face, ``pcw`` (m, w, 4) each corner's weights over that face's corners, ``pinit`` the initial
triangle. A field cuts a polygon
whose values span some of its levels into the slabs between consecutive levels: a slab's corners are
the polygon's corners with values in the slab (ends included) and, on each side of the polygon in
turn, its crossings of the slab's two levels, in their order along that side. A crossing belongs to
the side (its two end vertices) and the level, so the polygon on the other side makes the same one.
Pieces are kept whole, and only triangulated at the end (:func:`best_fans`): splitting a long
thin slab along a diagonal before the next field cuts it would leave needle-sharp corners there.
Only a piece whose values do not rise once and fall once around it (a non-linear field on corners
in line) is triangulated before the cut, and never into flat triangles (corners in line on two of
its sides leave every fan one, which the cut would cross twice on its one straight side).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .. import arrays
from .cuttri import no_flat_triangulations
from .faces import corner_angles

K = 48  # the most corners a piece may have
FLAT_FAN = 1e-6  # radians: a fan with a smaller angle has a flat triangle (three corners in line)


def as_polygons(tv, cw):
    """Triangles (t, 3) with corner weights (t, 3, 4) as polygon arrays ``(pv, pn, pcw)``."""
    return np.asarray(tv, np.int64), np.full(len(tv), 3, np.int64), np.asarray(cw, np.float64)


def _next(pn, width=None):
    """(m, width) the slot after each slot of polygons with ``pn`` corners (cyclic; ``width`` by
    default the most corners)."""
    width = int(pn.max(initial=3)) if width is None else width
    nxt = np.arange(1, width + 1)[None, :].repeat(len(pn), axis=0)  # (the slots past pn: unused)
    nxt[nxt >= pn[:, None]] = 0
    return nxt


def _unimodal(ph, pn):
    """(m,) bool: whether the values around each polygon rise once and fall once (cyclically, equal
    neighbours ignored), so that every level between its smallest and largest crosses its boundary
    twice. Snapped and exact values of a non-linear field can break that on polygons with corners in
    line (a hanging vertex put into a side)."""
    kp = int(pn.max(initial=0))
    if kp <= 3:
        return np.ones(len(pn), bool)
    v = ph[:, :kp]
    valid = np.arange(kp)[None, :] < pn[:, None]
    nxt = _next(pn)[:, :kp]
    d = np.where(valid, np.sign(v[np.arange(len(pn))[:, None], nxt] - v), 0.0)
    last = np.zeros(len(pn))
    for c in range(kp):  # the last non-zero step of each polygon: where the cyclic walk starts
        last = np.where(d[:, c] != 0, d[:, c], last)
    changes = np.zeros(len(pn), np.int64)
    for c in range(kp):
        cur = np.where(d[:, c] != 0, d[:, c], last)
        changes += cur != last
        last = cur
    return changes <= 2


def _as_triangles(work, p, ph):
    """Fan the polygons ``p`` (values ``ph``) into triangle polygons; returns their rows and values."""
    pn = work.pn[p]
    tv, tcw, owner = best_fans(work.X, work.pv[p], pn, work.pcw[p])
    pv, tn, pcw = as_polygons(tv, tcw)
    work.palive[p] = False
    first = len(work.pn)
    work.append_polygons(pv, tn, work.psrc[p][owner], pcw, work.pinit[p][owner])
    valid = np.arange(ph.shape[1])[None, :] < pn[:, None]
    ids, vals = work.pv[p][:, : ph.shape[1]][valid], ph[valid]  # a corner's value is its vertex's
    order = np.argsort(ids, kind="stable")
    out = np.full((len(tv), ph.shape[1]), np.nan)
    out[:, :3] = vals[order][np.searchsorted(ids[order], tv)]
    return np.arange(first, len(work.pn)), out


def cut_polygons(work, field, levels, p, ph):
    """Cut the polygons ``p`` (their values ``ph`` (m, K)) along ``levels``; returns the cut ones."""
    odd = ~_unimodal(ph, work.pn[p]) | (work.pn[p] > K - 2)  # (a piece has at most 2 corners more)
    if odd.any():  # cut those as triangles (three values always rise once and fall once)
        rows, values = _as_triangles(work, p[odd], ph[odd])
        p, ph = np.concatenate([p[~odd], rows]), np.concatenate([ph[~odd], values])
    pn = work.pn[p]
    valid = np.arange(ph.shape[1])[None, :] < pn[:, None]
    mn = np.where(valid, ph, np.inf).min(axis=1)
    mx = np.where(valid, ph, -np.inf).max(axis=1)
    # a value equal to a level counts as above it (a corner on a line is the crossing there)
    k_lo = np.searchsorted(levels, mn, side="right")
    ncut = np.maximum(np.searchsorted(levels, mx, side="right") - k_lo, 0)
    hit = ncut > 0
    if not hit.any():
        return p[:0]
    p, ph, pn, valid, k_lo, ncut = p[hit], ph[hit], pn[hit], valid[hit], k_lo[hit], ncut[hit]
    kp = int(pn.max())  # the widest polygon here: the arrays need no more columns
    ph, valid = np.ascontiguousarray(ph[:, :kp]), valid[:, :kp]
    pv, pcw = work.pv[p, :kp], work.pcw[p, :kp]
    nxt = _next(pn)[:, :kp]
    rows = np.arange(len(p))[:, None]
    b, pb = pv[rows, nxt], ph[rows, nxt]
    lo_v, hi_v = np.minimum(ph, pb), np.maximum(ph, pb)
    e0 = np.searchsorted(levels, np.where(valid, lo_v, np.inf), side="right")
    cnt = np.where(valid, np.searchsorted(levels, np.where(valid, hi_v, -np.inf), side="right") - e0, 0)
    cnt = np.maximum(cnt, 0)
    flat = np.flatnonzero(cnt)  # (polygon, side) places with crossings, row by row
    reps = np.take(cnt, flat)
    flat = np.repeat(flat, reps)
    q = flat // kp
    level = arrays.ranges(np.take(e0, np.flatnonzero(cnt)), reps)
    va, vb = np.take(pv, flat), np.take(b, flat)
    fa, fb = np.take(ph, flat), np.take(pb, flat)
    CA = np.take(pcw.reshape(-1, 4), flat, axis=0)  # the weights of each side's two ends
    CB = np.take(pcw.reshape(-1, 4), q * kp + np.take(nxt, flat), axis=0)
    # a level the upper end reaches exactly crosses there: that corner, no new vertex
    c = np.take(levels, level)
    at_a, at_b = fa == c, fb == c
    on_end = at_a | at_b
    inner = np.flatnonzero(~on_end)
    lv, va, vb, fa, fb = level[inner], va[inner], vb[inner], fa[inner], fb[inner]
    swap = va > vb
    lo, hi = np.where(swap, vb, va), np.where(swap, va, vb)
    plo, phi_ = np.where(swap, fb, fa), np.where(swap, fa, fb)
    cwa, cwb = CA[inner], CB[inner]
    cwlo, cwhi = np.where(swap[:, None], cwb, cwa), np.where(swap[:, None], cwa, cwb)
    ids, u = work.new_vertices(
        lo,
        hi,
        lv,
        lambda r: edge_roots(work, lo[r], hi[r], plo[r], phi_[r], lv[r], levels),
        np.take(work.psrc[p], q[inner]),
        cwlo,
        cwhi,
    )
    ids_all = np.where(at_a, np.take(pv, flat), np.take(b, flat))
    cw = np.where(at_a[:, None], CA, CB)
    ids_all[inner] = ids
    cw[inner] = (1.0 - u)[:, None] * cwlo + u[:, None] * cwhi
    ids = ids_all
    width = int(ncut.max())
    # per polygon, side and level from its lowest: the crossing's vertex and its row in cw
    cid = np.full((len(p), kp, width + 1), -1, np.int64)
    crow = np.zeros((len(p), kp, width + 1), np.int64)
    rel = level - np.take(k_lo, q)
    inside = np.flatnonzero((rel >= 0) & (rel < width + 1))
    at = flat[inside] * (width + 1) + rel[inside]
    cid.reshape(-1)[at] = ids[inside]
    crow.reshape(-1)[at] = inside
    _pieces(work, p, ph, pv, pcw, pb, valid, k_lo, ncut, levels, cid, crow, cw)
    return p


def _pieces(work, p, ph, pv, pcw, pb, valid, k_lo, ncut, levels, cid, crow, cw):
    """Replace the polygons ``p`` by their slabs (see the module notes); ``cid`` (m, kp, c) the
    crossing on each side at each level from the polygon's lowest (-1: none), ``cw[crow]`` its
    corner weights."""
    npc = ncut + 1
    owner = np.repeat(np.arange(len(p)), npc)
    j = arrays.ranges(np.zeros(len(p), np.int64), npc)
    kj = np.take(k_lo, owner) + j
    lo_val = np.where(j > 0, np.take(levels, np.maximum(kj - 1, 0)), -np.inf)
    hi_val = np.where(j < np.take(ncut, owner), np.take(levels, np.minimum(kj, len(levels) - 1)), np.inf)
    P, kp, width = len(owner), pv.shape[1], cid.shape[2]
    # the weights are carried as rows of one table (the corners' weights, then the crossings')
    table = np.concatenate([pcw.reshape(-1, 4), cw])
    side = owner[:, None] * kp + np.arange(kp)[None, :]  # (P, kp) each side's place in (m, kp)
    phv, pbv = np.take(ph, side), np.take(pb, side)
    vo = np.take(valid, side)
    keep = vo & (phv >= lo_val[:, None]) & (phv < hi_val[:, None])
    rising = pbv > phv
    ids = np.empty((P, kp, 3), np.int64)  # per side: its first corner, then its crossings
    wid = np.empty((P, kp, 3), np.int64)
    ids[:, :, 0] = np.where(keep, np.take(pv, side), -1)
    wid[:, :, 0] = side
    cid_flat, crow_flat = cid.reshape(-1), crow.reshape(-1)
    cross = []  # per slab boundary (lower, upper): each side's crossing (-1: none) and its weights' row
    for edge_level, bound in ((j - 1, lo_val), (j, hi_val)):
        at = side * width + np.clip(edge_level, 0, width - 1)[:, None]
        # the crossing of this slab boundary on each side, if the side crosses it strictly
        has = (phv >= bound[:, None]) != (pbv >= bound[:, None])
        has &= vo & np.isfinite(bound)[:, None]
        cross.append((np.where(has, np.take(cid_flat, at), -1), pcw.shape[0] * kp + np.take(crow_flat, at)))
    (id_lo, w_lo), (id_hi, w_hi) = cross
    # along a rising side the lower boundary's crossing comes first
    ids[:, :, 1], ids[:, :, 2] = np.where(rising, id_lo, id_hi), np.where(rising, id_hi, id_lo)
    wid[:, :, 1], wid[:, :, 2] = np.where(rising, w_lo, w_hi), np.where(rising, w_hi, w_lo)
    ids, wid = ids.reshape(-1), wid.reshape(-1)
    nz = np.flatnonzero(ids >= 0)  # row by row, in order around each piece
    rows = nz // (3 * kp)
    count = np.bincount(rows, minlength=P)
    seq = np.take(ids, nz)
    # a corner that is also the crossing next to it appears twice in a row: keep it once
    k = np.arange(len(rows))
    start = np.cumsum(count) - count  # each piece's first place in seq
    prev = np.where(k > np.take(start, rows), k - 1, np.take(start + count - 1, rows))
    once = (seq != np.take(seq, prev)) | (np.take(count, rows) == 1)
    rows, nz, seq = rows[once], nz[once], seq[once]
    count = np.bincount(rows, minlength=P)
    if count.max() > K:
        raise ValueError("a piece of the cut has more corners than the working arrays hold")
    width = int(count.max())
    at = np.arange(len(rows)) + (rows * width - np.take(np.cumsum(count) - count, rows))
    new_v = np.full((P, width), -1, np.int64)
    new_v.reshape(-1)[at] = seq
    new_cw = np.zeros((P, width, 4))
    new_cw.reshape(-1, 4)[at] = np.take(table, np.take(wid, nz), axis=0)
    good = (count >= 3) & _has_area(work, new_v, count)
    flat = np.flatnonzero(~good & (count >= 3))
    if len(flat):  # a piece of corners in line: the piece beside its longest side takes its corners
        new_v, count, new_cw = _take_in_line(work, new_v, count, new_cw, owner, good, flat)
    work.palive[p] = False
    work.changed = arrays.sorted_unique(np.concatenate([work.changed, work.psrc[p]]))
    work.append_polygons(
        new_v[good], count[good], work.psrc[p][owner[good]], new_cw[good], work.pinit[p][owner[good]]
    )


def _take_in_line(work, pv, pn, pcw, owner, good, flat):
    """The pieces ``pv`` (P, w), ``pn``, ``pcw`` with the corners of each piece ``flat`` (corners in
    line, dropped) put, in order, into the side of a kept piece of the same polygon (``good``,
    ``owner``) that joins its two ends: else they would hang on that side (a T-junction)."""
    pv, pn, pcw = [x.tolist() for x in (pv, pn)] + [list(pcw)]
    for f in flat.tolist():
        ids = pv[f][: pn[f]]
        X = work.X(np.asarray(ids, np.int64))
        d = X - X[0]
        axis = d[np.argmax(np.linalg.norm(d, axis=1))]
        t = d @ axis
        order = np.argsort(t, kind="stable")
        a, b = ids[order[0]], ids[order[-1]]
        for g in np.flatnonzero(good & (owner == owner[f])).tolist():
            k = pn[g]
            row = pv[g][:k]
            for c in range(k):
                if {row[c], row[(c + 1) % k]} != {a, b}:
                    continue
                run = order[1:-1] if row[c] == a else order[1:-1][::-1]
                inner = [i for i in run.tolist() if ids[i] not in (a, b)]
                if not inner or k + len(inner) > K:
                    break
                new_row = row[: c + 1] + [ids[i] for i in inner] + row[c + 1 :]
                cw = np.concatenate([pcw[g][: c + 1], pcw[f][inner], pcw[g][c + 1 : k]])
                pn[g] = len(new_row)
                pv[g], pcw[g] = new_row, cw
                break
    width = max(pn)
    out_v = np.full((len(pv), width), -1, np.int64)
    out_cw = np.zeros((len(pv), width, 4))
    for i, (row, cw) in enumerate(zip(pv, pcw)):
        out_v[i, : pn[i]] = row[: pn[i]]
        out_cw[i, : pn[i]] = cw[: pn[i]]
    return out_v, np.asarray(pn, np.int64), out_cw


def _has_area(work, pv, pn):
    """(m,) bool: whether each polygon encloses area (corners in line, as a piece made only of
    corners on one level line, do not)."""
    ok = pn >= 3
    r = np.flatnonzero(ok)
    if not len(r):
        return ok
    width = int(pn[r].max())
    ids = np.where(pv[r, :width] >= 0, pv[r, :width], pv[r, :1])
    X = work.X(ids.T.reshape(-1)).reshape(width, len(r), 3)  # (corner, polygon, xyz)
    x, y, z = (X[:, :, j] - X[:1, :, j] for j in range(3))
    # the cross products of consecutive corners' offsets from corner 0, summed over the corners
    # (the padding repeats corner 0: adds nothing)
    area = [(a[:-1] * b[1:] - b[:-1] * a[1:]).sum(axis=0) for a, b in ((y, z), (z, x), (x, y))]
    size = np.maximum(np.maximum(np.abs(x).max(axis=0), np.abs(y).max(axis=0)), np.abs(z).max(axis=0))
    ok[r] = np.sqrt(area[0] * area[0] + area[1] * area[1] + area[2] * area[2]) > 1e-9 * size * size
    return ok


def edge_roots(work, lo, hi, plo, phi_, level, levels):
    """The crossing fractions of ``levels[level]`` on the sides lo-hi (values ``plo``, ``phi_``; rows
    sorted by side, then level): roots of ``phi`` where they converge and keep the levels' order along
    the side; else, for the whole side, the linear guesses (a side across a jump of ``phi``)."""
    c = levels[level]
    guess = (c - plo) / (phi_ - plo)
    if not work._constrain:  # a cut across the line need not sit exactly on its level
        return guess
    u, err = work._root(lo, hi, c, plo, phi_)
    bad = err > work.root_tolerance * np.abs(phi_ - plo)
    same = (lo[1:] == lo[:-1]) & (hi[1:] == hi[:-1])
    step = np.diff(u)
    bad[1:] |= same & np.where(phi_[1:] > plo[1:], step <= 0, step >= 0)
    side = np.cumsum(np.r_[True, ~same]) - 1
    worse = np.zeros(side[-1] + 1 if len(side) else 0, bool)
    worse[side[bad]] = True
    return np.where(worse[side], guess, u)


def best_fans(positions, pv, pn, pcw, angles=False):
    """Triangles of the convex polygons ``pv`` (m, K), ``pn`` corners: for each, the fan from one of its
    corners whose smallest angle is largest (the first on ties); where every fan has a flat triangle
    (corners in line on two of its sides, :data:`FLAT_FAN`), :func:`.cuttri.no_flat_triangulations` instead;
    ``positions(ids) -> (k, 3)``. Returns ``(tv (t, 3), tcw (t, 3, 4), owner (t,))``, and with
    ``angles`` also (t,) each triangle's smallest angle in radians where the fans measured it (nan
    for the triangles taken whole and those of :func:`.cuttri.no_flat_triangulations`)."""
    tv, tcw, owner, tmin = [], [], [], []
    for k in np.unique(pn).tolist():
        r = np.flatnonzero(pn == k)
        if k == 3:  # one fan
            tv.append(pv[r, :3])
            tcw.append(pcw[r, :3])
            owner.append(r)
            tmin.append(np.full(len(r), np.nan))
            continue
        fans, tris, which = _fans(k)
        P = positions(pv[r, :k].reshape(-1)).reshape(len(r), k, 3)
        T = np.take(P, tris.reshape(-1), axis=1).reshape(-1, 3, 3)  # each distinct triangle once
        q = corner_angles(np.ascontiguousarray(T.transpose(2, 1, 0))).min(axis=1).reshape(len(r), -1)
        fan_q = q[:, which].reshape(len(r), k, k - 2)
        best = fan_q.min(axis=2)
        pick = np.argmax(best, axis=1)
        corners = fans[pick]  # (len(r), k - 2, 3)
        chosen = fan_q[np.arange(len(r)), pick]  # (a triangle's angles do not depend on its first corner)
        flat = np.flatnonzero(best.max(axis=1) < FLAT_FAN)
        if len(flat):
            corners[flat] = no_flat_triangulations(P[flat], np.full(len(flat), k))
            chosen[flat] = np.nan
        tv.append(np.take_along_axis(pv[r, :k], corners.reshape(len(r), -1), axis=1).reshape(-1, 3))
        at = (r[:, None] * pcw.shape[1] + corners.reshape(len(r), -1)).reshape(-1)
        tcw.append(np.take(pcw.reshape(-1, 4), at, axis=0).reshape(-1, 3, 4))
        owner.append(np.repeat(r, k - 2))
        tmin.append(chosen.reshape(-1))
    out = np.concatenate(tv), np.concatenate(tcw), np.concatenate(owner)
    return (*out, np.concatenate(tmin)) if angles else out


@lru_cache(maxsize=64)
def _fans(k):
    """The fans of a k-gon: ``(fans (k, k - 2, 3) corner places, tris (u, 3) the distinct triangles
    among them, which (k (k - 2),) each fan triangle's row in tris)``. A triangle met again with its
    corners rotated is the same one (its angles are the same numbers in another order)."""
    fans = np.array([[[s, (s + t) % k, (s + t + 1) % k] for t in range(1, k - 1)] for s in range(k)])
    rows = {}
    which = []
    for a, b, c in fans.reshape(-1, 3).tolist():
        rot = min((a, b, c), (b, c, a), (c, a, b))
        which.append(rows.setdefault(rot, len(rows)))
    tris = np.array(sorted(rows, key=rows.get))
    return fans, tris, np.array(which)
