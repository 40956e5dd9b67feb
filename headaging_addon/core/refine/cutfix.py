"""The transition ring of a cut refinement (:mod:`.cut`) and its assembly into a refinement plan.

:func:`repair_hanging` finds every face (or working triangle) that has new vertices on its sides
but was not cut itself, and triangulates it with them; :func:`assemble_cut` turns the finished
:class:`.cut.CutWork` into a :class:`.plan.RefinementPlan` (the same fields as the bisection's).
"""

from __future__ import annotations

import functools

import numpy as np

from .. import arrays
from ..errors import MeshError
from . import smooth as refine_smooth
from .faces import corner_angles, min_corner_angle
from .tables import _SHIFT, edge_keys, key_vertices
from .weights import csr_matrix, vertex_weights


class CarrierTable(tuple):
    """``(keys, parameters, ids)`` of the new vertices on base edges, sorted by (key, parameter), with
    the search arrays of :func:`_inside` made once: ``distinct`` (d,) sorted keys and ``comp`` (k,)
    each point's key rank plus half its parameter (sorted, as parameters lie in [0, 1])."""

    def __new__(cls, keys, s, ids):
        table = super().__new__(cls, (keys, s, ids))
        step = keys[1:] != keys[:-1]
        table.distinct = keys[np.r_[True, step]] if len(keys) else keys
        table.comp = np.r_[0, np.cumsum(step)] + 0.5 * s if len(keys) else s
        table._runs = None
        return table

    def runs(self):
        """``(span, s, ids)``: per carrier key (a Python int) its rows ``(start, stop)`` in the table, and
        the parameters and ids as Python lists (made once, for :func:`_points_between`)."""
        if self._runs is None:
            keys, s, ids = self
            first = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]]) if len(keys) else keys
            stop = np.r_[first[1:], len(keys)] if len(keys) else keys
            span = dict(zip(keys[first].tolist(), zip(first.tolist(), stop.tolist())))
            self._runs = (span, s.tolist(), ids.tolist())
        return self._runs


def _carrier_keys(work):
    """The new vertices lying on base edges (their numbers, (c,)) and their carriers' edge keys (c,)."""
    on = np.flatnonzero(work.carrier[:, 0] >= 0)
    return on, (work.carrier[on, 0] << _SHIFT) | work.carrier[on, 1]


def _carrier_table(work):
    """Sorted carrier keys, parameters and ids of the new vertices lying on base edges (a
    :class:`CarrierTable`)."""
    on, key = _carrier_keys(work)
    order = arrays.lexsort_unit(work.cs[on], key)
    return CarrierTable(key[order], work.cs[on][order], on[order] + work.n)


def _edge_carriers(work, p, q, src, cwp, cwq):
    """Base edge key each triangle side (p, q) lies on (-1: none) and the parameters of p and q on it."""
    n = work.n
    k = len(p)
    key = np.full(k, -1, np.int64)
    sp, sq = np.zeros(k), np.zeros(k)
    pb, qb = p < n, q < n
    both = np.flatnonzero(pb & qb)
    if len(both):
        fs = work.fs
        size = fs[src[both] + 1] - fs[src[both]]
        gap = (np.argmax(cwq[both], axis=1) - np.argmax(cwp[both], axis=1)) % size
        edge = both[(gap == 1) | (gap == size - 1)]
        key[edge] = edge_keys(p[edge], q[edge])
        sp[edge] = (p[edge] > q[edge]).astype(float)
        sq[edge] = 1.0 - sp[edge]
    ckey = (work.carrier[:, 0] << _SHIFT) | work.carrier[:, 1]  # per new vertex (-1: none)
    for a, b, sa, sb, ab, bb in ((p, q, sp, sq, pb, qb), (q, p, sq, sp, qb, pb)):
        r = np.flatnonzero(~ab)
        ja = a[r] - n
        ka = ckey[ja]
        lo_a = work.carrier[ja, 0]
        # the other end: the same carrier, or one of its two base vertices
        other_new = ~bb[r]
        same_new = other_new & (ckey[np.where(other_new, b[r] - n, 0)] == ka)
        at_lo = ~other_new & (b[r] == lo_a)
        at_hi = ~other_new & (b[r] == work.carrier[ja, 1])
        good = (lo_a >= 0) & (same_new | at_lo | at_hi)
        rr = r[good]
        key[rr] = ka[good]
        sa[rr] = work.cs[ja[good]]
        sb[rr] = np.where(
            same_new[good], work.cs[np.where(same_new[good], b[rr] - n, 0)], at_hi[good].astype(float)
        )
    return key, sp, sq


def _inside(table, key, s0, s1):
    """How many carrier points lie on ``key`` strictly between ``s0`` and ``s1`` (either order).

    Vectorised: the table (a :class:`CarrierTable`) is sorted by (key, parameter) and parameters lie
    in [0, 1], so ``rank(key) + parameter / 2`` orders it whole and one search per bound counts each
    range."""
    if not len(table[0]):
        return np.zeros(len(key), np.int64)
    lo, hi = np.minimum(s0, s1), np.maximum(s0, s1)
    distinct, comp = table.distinct, table.comp
    rank = np.minimum(np.searchsorted(distinct, key), len(distinct) - 1)
    found = (distinct[rank] == key) & (key >= 0)
    count = np.searchsorted(comp, rank + 0.5 * hi, side="left") - np.searchsorted(
        comp, rank + 0.5 * lo, side="right"
    )
    return np.where(found, np.maximum(count, 0), 0)


def _points_between(table, key, s0, s1):
    """Ids and parameters of the carrier points on ``key`` (an int) strictly between s0 and s1, ordered
    from s0 (two lists)."""
    span, s, ids = table.runs()
    a, b = span.get(key, (0, 0))
    lo, hi = min(s0, s1), max(s0, s1)
    inside = [i for i in range(a, b) if lo < s[i] < hi]
    if s1 < s0:
        inside.reverse()
    return [ids[i] for i in inside], [s[i] for i in inside]


def _sides(work, table, a, b, src, cwa, cwb, use=None):
    """Carrier key (w, m) (-1: none) and parameters of both ends of the sides ``(a, b)`` (m, w) of m
    polygons of source faces ``src`` (m,), their ends' corner weights ``cwa``, ``cwb`` (m, w, 4) and
    ``use`` (m, w) the sides that exist (default all); also whether each polygon has carrier points
    strictly inside a side (m,). Only the sides with both ends on the table's carriers (a carrier
    point, or an end of its base edge) are looked at: no other side can hold points (the others get
    key -1, which :func:`_polygon` treats as an edge without points)."""
    m, w = a.shape
    ends = np.zeros(work.n + len(work.pos), bool)
    lo, hi = key_vertices(table.distinct)
    ends[lo] = ends[hi] = True
    ends[table[2]] = True
    af, bf = a.T.reshape(-1), b.T.reshape(-1)
    look = ends[af] & ends[bf]
    if use is not None:
        look &= use.T.reshape(-1)
    sel = np.flatnonzero(look)
    sel = sel[_on_one_carrier(work, table, np.take(af, sel), np.take(bf, sel))]
    j, i = sel % m, sel // m
    key, sa, sb = np.full(w * m, -1, np.int64), np.zeros(w * m), np.zeros(w * m)
    key[sel], sa[sel], sb[sel] = _edge_carriers(work, af[sel], bf[sel], src[j], cwa[j, i], cwb[j, i])
    need = np.zeros(m, bool)
    need[j[_inside(table, key[sel], sa[sel], sb[sel]) > 0]] = True
    return key.reshape(w, m), sa.reshape(w, m), sb.reshape(w, m), need


def _on_one_carrier(work, table, a, b):
    """(k,) bool: whether the sides ``a``-``b`` may lie on one base edge holding carrier points: two new
    vertices on one carrier, a new vertex and an end of its carrier, or two base vertices whose edge
    has points (a side failing this has none strictly inside; :func:`_edge_carriers` decides the rest)."""
    n = work.n
    an, bn = a >= n, b >= n
    ca = np.take(work.carrier, np.where(an, a - n, 0), axis=0)
    cb = np.take(work.carrier, np.where(bn, b - n, 0), axis=0)
    same = (ca[:, 0] == cb[:, 0]) & (ca[:, 1] == cb[:, 1]) & (ca[:, 0] >= 0)
    a_end = (ca[:, 0] == b) | (ca[:, 1] == b)
    b_end = (cb[:, 0] == a) | (cb[:, 1] == a)
    ok = np.where(an, np.where(bn, same, a_end), np.where(bn, b_end, False))
    base = np.flatnonzero(~an & ~bn)
    ok[base] = arrays.in_sorted(edge_keys(a[base], b[base]), table.distinct)
    return ok


def insert_hanging(work, p):
    """Put into the polygons ``p`` the new vertices earlier fields made on their sides (a face next to
    an earlier field's faces has them hanging on its shared base edges) before a field cuts them, so
    that its crossings fall on the pieces of those sides: returns the polygons to cut instead."""
    table = _carrier_table(work)
    if not len(table[0]) or not len(p):
        return p
    from .cutpoly import K, _next

    pn, pv, pcw, src = work.pn[p], work.pv[p], work.pcw[p], work.psrc[p]
    w = int(pn.max())
    nxt = _next(pn)[:, :w]
    rows = np.arange(len(p))[:, None]
    use = np.arange(pv.shape[1])[None, :w] < pn[:, None]
    a, b = np.where(use, pv[:, :w], 0), np.where(use, pv[rows, nxt], 0)
    key, sa, sb, need = _sides(work, table, a, b, src, pcw[:, :w], pcw[rows, nxt], use)
    if not need.any():
        return p
    new_v, new_n, new_c, owners = [], [], [], []
    for q in np.flatnonzero(need).tolist():
        k = int(pn[q])
        corners = [(int(pv[q, i]), pcw[q, i]) for i in range(k)]
        sides = list(zip(key[:k, q].tolist(), sa[:k, q].tolist(), sb[:k, q].tolist()))
        ids, cws, side = _polygon(table, corners, sides)
        if len(ids) > K - 2:  # too many corners for the working arrays: its triangles instead
            tris = _triangulate(work.X(np.asarray(ids, np.int64)), side)
            pieces, weights = [[ids[c] for c in t] for t in tris], [[cws[c] for c in t] for t in tris]
        else:
            pieces, weights = [ids], [cws]
        for ids_, cws_ in zip(pieces, weights):
            v = np.full(K, -1, np.int64)
            v[: len(ids_)] = ids_
            c = np.zeros((K, 4))
            c[: len(ids_)] = np.stack(cws_)
            new_v.append(v)
            new_n.append(len(ids_))
            new_c.append(c)
            owners.append(q)
    old = p[need]
    work.palive[old] = False
    work.changed = arrays.sorted_unique(np.concatenate([work.changed, work.psrc[old]]))
    first = len(work.pn)
    owners = p[np.asarray(owners, np.int64)]
    work.append_polygons(
        np.stack(new_v), np.asarray(new_n), work.psrc[owners], np.stack(new_c), work.pinit[owners]
    )
    return np.concatenate([p[~need], np.arange(first, len(work.pn))])


def _ring_polygons(work, table, ring):
    """``(face, ids, cws, side, -1)`` of the transition ring's faces with their sides' carrier points."""
    fv, fs = work.fv, work.fs
    size = fs[ring + 1] - fs[ring]
    at = arrays.ranges(fs[ring], size)
    nxt = at + 1
    nxt[np.cumsum(size) - 1] = fs[ring]
    va, vb = fv[at], fv[nxt]
    keys = edge_keys(va, vb).tolist()
    sa, sb = (va > vb).astype(float).tolist(), (va < vb).astype(float).tolist()
    va = va.tolist()
    eye = np.eye(4)
    polys, o = [], 0
    for f, k in zip(ring.tolist(), size.tolist()):
        corners = [(va[o + c], eye[c]) for c in range(k)]
        sides = list(zip(keys[o : o + k], sa[o : o + k], sb[o : o + k]))
        polys.append((f,) + _polygon(table, corners, sides) + (-1,))
        o += k
    return polys


def repair_hanging(work):
    """Triangulate, with the new vertices on their sides, the faces and working triangles not cut."""
    table = _carrier_table(work)
    if not len(table[0]):
        return
    t = np.flatnonzero(work.alive)
    tv, src, tcw = work.tv[t], work.tsrc[t], work.tcw[t]
    roll = [1, 2, 0]
    key, sp, sq, need = _sides(work, table, tv, tv[:, roll], src, tcw, tcw[:, roll])
    polys = []  # (source face, vertex ids, corner weights (k, 4), side of each polygon edge start)
    hit = np.flatnonzero(need)
    sides3 = zip(key[:, hit].T.tolist(), sp[:, hit].T.tolist(), sq[:, hit].T.tolist())
    for i, (ks, ps, qs) in zip(hit.tolist(), sides3):
        corners = [(int(tv[i, e]), tcw[i, e]) for e in range(3)]
        polys.append((int(src[i]),) + _polygon(table, corners, list(zip(ks, ps, qs))) + (int(t[i]),))
    work.alive[t[need]] = False
    ring = _transition_faces(work, table)
    polys += _ring_polygons(work, table, ring)
    work.ring = arrays.merge_sorted(work.ring, ring)
    if ring.size:
        work.faces = arrays.merge_sorted(work.faces, ring)
    work.changed = arrays.sorted_unique(
        np.concatenate([work.changed, np.asarray([p[0] for p in polys], np.int64)])
    )
    if not polys:
        return
    init = dict(zip(t[need].tolist(), work.tinit[t[need]].tolist()))
    all_ids = np.asarray([v for p in polys for v in p[1]], np.int64)
    Ps = np.split(work.X(all_ids), np.cumsum([len(p[1]) for p in polys])[:-1])
    corners, new_s, new_i, angles, o = [], [], [], [], 0
    for (f, ids, _cws, side, parent), P, quality in zip(polys, Ps, _qualities(Ps)):
        k = len(ids)
        tris = _triangulate(P, side, quality)
        corners += [(o + a, o + b, o + c) for a, b, c in tris]
        at = _triples(k)[1]
        angles += [quality[at[a][c][b - a - 1]] for a, b, c in tris]  # (the triangles' smallest angles)
        new_s += [f] * len(tris)
        new_i += [init.get(parent, -1)] * len(tris)
        o += k
    if corners:
        idx = np.asarray(corners, np.int64)
        C = np.stack([c for p in polys for c in p[2]])
        work._append_tris(
            all_ids[idx], np.asarray(new_s, np.int64), C[idx], np.asarray(new_i, np.int64), np.asarray(angles)
        )


def _polygon(table, corners, sides):
    """The polygon of ``corners`` [(id, cw (4,))] with the carrier points of each side inserted:
    ``(ids, cws, side)`` with ``side[j]`` the side index of the polygon edge from vertex j."""
    ids, cws, side = [], [], []
    k = len(corners)
    for c in range(k):
        (vp, wp), (_vq, wq) = corners[c], corners[(c + 1) % k]
        ids.append(vp)
        cws.append(wp)
        side.append(c)
        key, s0, s1 = sides[c]
        if key < 0:
            continue
        pts, ss = _points_between(table, key, s0, s1)
        for v, s in zip(pts, ss):
            f = (s - s0) / (s1 - s0)
            ids.append(v)
            cws.append((1.0 - f) * wp + f * wq)
            side.append(c)
    return ids, cws, side


def transition_faces(work):
    """The transition ring of ``work`` (:func:`_transition_faces`) as it stands."""
    table = _carrier_table(work)
    return _transition_faces(work, table) if len(table[0]) else np.zeros(0, np.int64)


def _transition_faces(work, table):
    """Base faces outside the working set with new vertices on their sides (the transition ring)."""
    keys = arrays.sorted_distinct(table[0])
    counts, faces = work.nbh.faces_of_edges(keys)
    ring = arrays.not_in_sorted(arrays.sorted_unique(faces), work.faces)
    sizes = work.fs[ring + 1] - work.fs[ring]
    if np.any(sizes > 4):
        f = int(ring[np.argmax(sizes > 4)])
        raise MeshError(
            f"face {f} has {int(sizes.max())} corners next to the refined region: only triangles and "
            "quads can take the transition (triangulate the n-gons first)"
        )
    return ring


@functools.lru_cache(maxsize=64)
def _triples(k):
    """Corner places (t, 3) of every triangle ``(i, m, j)``, i < m < j, of a k-gon (in that order), and
    ``at[i][j]``: the rows of the triangles (i, m, j), m = i + 1 .. j - 1."""
    tri = [(i, m, j) for i in range(k) for m in range(i + 1, k) for j in range(m + 1, k)]
    at = [[[] for _ in range(k)] for _ in range(k)]
    for r, (i, _m, j) in enumerate(tri):
        at[i][j].append(r)
    return np.array(tri, np.int64).reshape(-1, 3), at


def _qualities(Ps):
    """:func:`_triangulate`'s table for each polygon of ``Ps`` [(k, 3)]: the smallest angle (radians) of
    every triangle of its points, a list in :func:`_triples` order; one pass for all."""
    if not Ps:
        return []
    places, offset = [], 0
    for P in Ps:
        places.append(_triples(len(P))[0] + offset)
        offset += len(P)
    Pt = np.ascontiguousarray(np.concatenate(Ps)[np.concatenate(places)].transpose(2, 1, 0))
    q = corner_angles(Pt).min(axis=1).tolist()
    out, at = [], 0
    for rows in places:
        out.append(q[at : at + len(rows)])
        at += len(rows)
    return out


def _triangulate(P, side, quality=None):
    """The triangulation of the polygon ``P`` (k, 3) with the largest smallest angle, no triangle having
    its three corners on one side (``side[j]``: the side of the edge from corner j). Dynamic programming
    over the polygon's chords; list of corner-place triples in polygon order. ``quality``: the polygon's
    table from :func:`_qualities`, when already made."""
    k = len(P)
    on = [(1 << side[j]) | (1 << side[j - 1]) for j in range(k)]  # the sides a corner lies on (bits)
    quality = _qualities([P])[0] if quality is None else quality
    at = _triples(k)[1]
    best = [[0.0] * k for _ in range(k)]  # best[i][j]: of the chord (i, j)
    choice = [[None] * k for _ in range(k)]
    for span in range(2, k):
        for i in range(k - span):
            j = i + span
            both, row = on[i] & on[j], best[i]
            top, arg = -1.0, None
            for m, r in zip(range(i + 1, j), at[i][j]):
                if both & on[m]:
                    continue
                q = quality[r]
                if m - i > 1:
                    q = min(q, row[m])
                if j - m > 1:
                    q = min(q, best[m][j])
                if q > top:
                    top, arg = q, m
            row[j], choice[i][j] = top, arg
    out, stack = [], [(0, k - 1)]
    while stack:
        i, j = stack.pop()
        m = choice[i][j]
        if m is None:
            raise MeshError("a face of the transition ring cannot be triangulated (degenerate)")
        out.append((i, m, j))
        if m - i > 1:
            stack.append((i, m))
        if j - m > 1:
            stack.append((m, j))
    return sorted(out)


class _Shim:
    """What :func:`.weights.vertex_weights` and :func:`.smooth.smooth_weights` read of a bisection."""

    class _P:
        def __init__(self, home):
            self.home = home

        def view(self, name):
            return self.home

    def __init__(self, home, local, faces, nbh):
        self.P, self.local, self.faces, self.nbh = self._P(home), local, faces, nbh


def _homes(work):
    """Home faces (p, 2) and weights (p, 2, 4) of every new vertex over their corners."""
    n, fv, fs = work.n, work.fv, work.fs
    p = len(work.pos)
    home = np.repeat(work.face[:, None], 2, axis=1)
    local = np.repeat(work.fcw[:, None], 2, axis=1)
    on = np.flatnonzero(work.carrier[:, 0] >= 0)
    if len(on):
        a, b = work.carrier[on, 0], work.carrier[on, 1]
        keys = (a << _SHIFT) | b
        counts, faces = work.nbh.faces_of_edges(keys)
        first = np.cumsum(counts) - counts
        h = np.stack([faces[first], faces[first + np.minimum(counts, 2) - 1]], axis=1)
        home[on] = h
        for s in (0, 1):
            f = h[:, s]
            corner = fv[fs[f, None] + np.minimum(np.arange(4), (fs[f + 1] - fs[f] - 1)[:, None])]
            w = np.zeros((len(on), 4))
            size = fs[f + 1] - fs[f]
            slots = np.arange(4) < size[:, None]
            w += np.where((corner == a[:, None]) & slots, (1.0 - work.cs[on])[:, None], 0.0)
            w += np.where((corner == b[:, None]) & slots, work.cs[on][:, None], 0.0)
            local[on, s] = w
    del n, p
    return home, local


def assemble_cut(work, n, fv, fs, fingerprint, smooth, plan_cls):
    """The :class:`.plan.RefinementPlan` of a finished cut (``plan_cls`` is that class) and the flat
    weights (p, n) of its new vertices (the plan's own when not ``smooth``)."""
    removed = work.changed
    keep = np.flatnonzero(work.alive & arrays.in_sorted(work.tsrc, removed))
    keep = keep[np.argsort(work.tsrc[keep], kind="stable")]
    tri, source, tcw = work.tv[keep], work.tsrc[keep], work.tcw[keep]
    home, local = _homes(work)
    shim = _Shim(home, local, np.sort(work.faces, kind="stable"), work.nbh)
    W_flat = vertex_weights(shim, n, fv, fs)
    W = refine_smooth.smooth_weights(shim, n, fv, fs, shim.faces) if smooth else W_flat
    cw = tcw.reshape(-1, 4)
    used = np.flatnonzero(cw != 0)  # row-major: rows in order, slots ascending
    indptr = np.zeros(len(cw) + 1, np.int64)
    np.cumsum(np.bincount(used >> 2, minlength=len(cw)), out=indptr[1:])
    corner = np.repeat(fs[source], 3)[used >> 2] + (used & 3)  # entry (row r, slot s) at 4 r + s
    corner_w = csr_matrix(cw.reshape(-1)[used], corner, indptr, (len(cw), len(fv)))
    angles = work.tmin[keep]  # (radians; nan where not known)
    unknown = np.flatnonzero(np.isnan(angles))
    if len(unknown):
        Pt = np.ascontiguousarray(work.X(tri[unknown].reshape(-1)).reshape(-1, 3, 3).transpose(2, 1, 0))
        angles[unknown] = corner_angles(Pt).min(axis=1)
    angles = np.degrees(angles)
    worst = int(np.argmin(angles))
    init = work.init_min_angle[arrays.in_sorted(work._init_faces, removed)] if len(work._init_faces) else []
    stats = {
        "method": "aligned",
        "placement": "smooth" if smooth else "flat",
        "edges_split": int(len(arrays.sorted_unique(_carrier_keys(work)[1]))),
        "bisections": 0,
        "vertices_added": int(len(work.pos)),
        "faces_removed": int(len(removed)),
        "faces_added": int(len(tri)),
        "region_faces": int(len(removed) - len(work.ring)),
        "ring_faces": int(len(work.ring)),
        "min_angle_before_deg": float(min_corner_angle(work.V, fv, fs, removed)),
        "min_angle_initial_deg": float(np.min(init)) if len(init) else None,
        "angle_bound_deg": None,
        "min_angle_after_deg": float(angles[worst]),
        "worst_face": int(source[worst]),
        "max_edge_ratio_after": None,
    }
    return plan_cls.of_triangles(
        n, len(fs) - 1, fingerprint, W, removed, tri, source, corner_w, stats
    ), W_flat
