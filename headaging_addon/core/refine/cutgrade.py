"""The transition ring of a cut refinement (:mod:`.cut`): the pieces beside a wrinkle band's rows.

Beside a band most pieces of the cut are coarse (a base face, or what lies beyond the band's last
row) with many close new vertices along one side. Fanned from a far corner, such a piece gives long
thin triangles whose planes follow chords under the curved skin: their lean from the surface normal
shows as streaks in smooth shading. Three steps shorten them:

- the cuts across a line (the field after the line's rows) end at the rows: the pieces beyond the
  outermost rows are held out of that cut (:func:`beyond_rows`), then take in the crossings made on
  their sides (:func:`take_in_crossings`), so the cuts do not run on to the faces' rims;
- the faces beyond the fields with new vertices on their sides (the transition ring) join the
  working set before anything is triangulated, so every piece is triangulated knowing all its
  points (:func:`rim_into_pieces`);
- a long side of a wide piece, lying on a side of the initial triangles, is split where the points
  at its ends are much closer than its length (:func:`split_long_sides`): pieces of equal length in
  the metric ``dx / h(x)``, ``h(x) = min(s0 + G x, s1 + G (L - x))`` (``G``: :data:`GROWTH`, or
  the slower :data:`GROWTH_FAR` on a side longer than :data:`REACH_GROW` times the half span of the
  narrowest rows, a mesh coarse for the band).

Pieces with new corners are then triangulated with the largest smallest angle
(:func:`.cuttri.no_flat_triangulations`, the pieces of a few corner counts at once); the wide ones
of :data:`CENTRE_MIN` corners or more with a side over :data:`REACH` half spans are fanned from a
new vertex at their centroid instead (:func:`.cutcentre.centre_fans`) unless that fan's smallest
angle is below the triangulation's and :data:`FLOOR`; the others are fanned
(:func:`.cutpoly.best_fans`).
"""

from __future__ import annotations

import numpy as np

from .. import arrays
from ..errors import HeadagingError
from . import cutpoly
from .cutcentre import centre_fans
from .cutfix import insert_hanging, transition_faces
from .cuttri import no_flat_triangulations
from .faces import corner_angles

GROWTH = 1.7  # how fast the spacing of a split grows away from a side's ends (slope)
GROWTH_FAR = 0.7  # the same on a side longer than REACH_GROW times the rows' half span (coarse)
REACH_GROW = 0.3  # (in half spans of the narrowest rows: the rows' width on each side)
REACH = 2.0  # a piece with a side longer than this times that half span is long (a centre fan)
SHORTEST = 0.2  # of a side's length: the spacing a split asks for at a base corner, at least
SHORTEST_NEW = 0.1  # the same at a new vertex
LONG_SIDE = 0.25  # a side shorter than this part of its polygon's longest is not split
WIDE = 0.25  # nor one of a polygon lower over it than this times LONG_SIDE times its length
END_ANGLE = np.radians(4.0)  # a side with a sharper corner of its polygon at an end is not split


def cut_to_rows(work, fields, b, max_new):
    """Cut ``work`` along ``fields[b]`` (:meth:`.cut.CutWork.cut`); a cut across a line (a field that
    does not constrain, after the line's rows) ends at the rows: the pieces beyond them
    (:func:`beyond_rows`) are held out and then take in the crossings made on their sides."""
    work._batch, field = b, fields[b]
    if field.constrain and len(field.levels) > 1:  # the half span of the narrowest rows so far
        half = 0.5 * (float(field.levels[-1]) - float(field.levels[0]))
        work.grade_scale = min(getattr(work, "grade_scale", np.inf), half)
    rows = fields[b - 1] if b and fields[b - 1].constrain and not field.constrain else None
    held, start = (beyond_rows(work, rows, field.faces) if rows is not None else None), len(work.pos)
    if held is not None:
        work.palive[held] = False
    work.cut(field, max_new)
    if held is not None:
        work.palive[held] = True
        take_in_crossings(work, held, start)


def beyond_rows(work, rows, faces):
    """The alive working polygons (ids) of the base ``faces`` (sorted; those the next cut may cut)
    that lie beyond the outermost levels of the field ``rows`` (every corner within half the last
    gap of the first level or below it, or of the last or above, and one farther than that gap):
    the pieces between a band's last row and its faces' rims."""
    p = np.flatnonzero(work.palive & arrays.in_sorted(work.psrc, np.asarray(faces, np.int64)))
    levels = np.asarray(rows.levels, np.float64)
    if not len(p) or len(levels) < 2:
        return p[:0]
    pn, pv = work.pn[p], work.pv[p]
    valid = np.arange(pv.shape[1])[None, :] < pn[:, None]
    ids, inv = arrays.unique_inverse(pv[valid])
    phi = np.full(valid.shape, np.nan)
    phi[valid] = np.asarray(rows.phi(work.X(ids)), np.float64)[inv]
    lo = levels[0] + 0.5 * (levels[1] - levels[0])
    hi = levels[-1] - 0.5 * (levels[-1] - levels[-2])
    # (a thin piece along the last row, narrower than the gap before it, is cut as the rows are)
    below = np.where(valid, phi <= lo, True).all(axis=1)
    below &= np.where(valid, phi, np.inf).min(axis=1) < levels[0] - (levels[1] - levels[0])
    above = np.where(valid, phi >= hi, True).all(axis=1)
    above &= np.where(valid, phi, -np.inf).max(axis=1) > levels[-1] + (levels[-1] - levels[-2])
    return p[below | above]


def take_in_crossings(work, p, start):
    """Put into the polygons ``p`` the new vertices from ``start`` on that lie on their sides (made on
    the same side of a polygon next to them, as that vertex's ``par`` ends), in order along each."""
    if start == len(work.pos) or not len(p):
        return
    j = np.arange(start, len(work.pos))
    size = work.n + len(work.pos)
    key = work.par[j, 0] * size + work.par[j, 1]
    order = np.lexsort((work.u[j], key))
    key, j = key[order], j[order]
    pn, pv, pcw = work.pn[p], work.pv[p], work.pcw[p]
    w = int(pn.max())
    pv, pcw = pv[:, :w], pcw[:, :w]
    valid = np.arange(w)[None, :] < pn[:, None]
    nxt = cutpoly._next(pn, w)
    a, b = pv, pv[np.arange(len(p))[:, None], nxt]
    kk = np.minimum(a, b) * size + np.maximum(a, b)
    lo = np.searchsorted(key, kk)
    cnt = np.where(valid, np.searchsorted(key, kk, side="right") - lo, 0)
    grow = np.flatnonzero(cnt.sum(axis=1) > 0)
    if not len(grow):
        return
    pn, pv, pcw, nxt, valid, lo, cnt, a, b = (x[grow] for x in (pn, pv, pcw, nxt, valid, lo, cnt, a, b))
    total = pn + cnt.sum(axis=1)
    if total.max() > cutpoly.K:
        raise HeadagingError("a piece beyond a band's rows has more corners than the working arrays hold")
    q, c = np.nonzero(valid)  # row by row: each corner, then the points on the side after it
    run = 1 + cnt[q, c]
    q, c, t = np.repeat(q, run), np.repeat(c, run), arrays.ranges(np.zeros(len(run), np.int64), run) - 1
    pt = t >= 0
    up = a[q, c] < b[q, c]
    at = np.where(up, lo[q, c] + t, lo[q, c] + cnt[q, c] - 1 - t)[pt]
    v = j[at]
    f = np.where(up[pt], work.u[v], 1.0 - work.u[v])
    ids = pv[q, c].copy()
    ids[pt] = work.n + v
    cw = pcw[q, c].copy()
    cw[pt] = (1.0 - f)[:, None] * pcw[q[pt], c[pt]] + f[:, None] * pcw[q[pt], nxt[q[pt], c[pt]]]
    slot = np.arange(len(q)) - (np.cumsum(total) - total)[q]
    width = int(total.max())
    out_v = np.full((len(grow), width), -1, np.int64)
    out_c = np.zeros((len(grow), width, 4))
    out_v[q, slot], out_c[q, slot] = ids, cw
    old = p[grow]
    work.palive[old] = False
    work.append_polygons(out_v, total, work.psrc[old], out_c, work.pinit[old])
    work.changed = arrays.sorted_unique(np.concatenate([work.changed, work.psrc[old]]))


def rim_into_pieces(work):
    """Triangulate the working polygons knowing all their points: the faces beyond the cut fields with
    new vertices on their sides (the transition ring) join the working set, every polygon takes in the
    new vertices on its sides, and then each is triangulated (:func:`triangulate_pieces`)."""
    ring = transition_faces(work)
    if len(ring):
        work.activate(ring)
        work.ring = ring
    insert_hanging(work, np.flatnonzero(work.palive))
    start = len(work.pos)
    holders = split_long_sides(work)
    if len(holders):  # (only the polygons holding the split sides take their points in)
        take_in_crossings(work, holders, start)
        more = transition_faces(work)  # the points hang on the faces beyond too (a second ring)
        if len(more):
            first = len(work.pn)
            work.activate(more)
            work.ring = arrays.merge_sorted(work.ring, more)
            insert_hanging(work, first + np.flatnonzero(work.palive[first:]))
    triangulate_pieces(work, np.flatnonzero(work.palive))


def split_long_sides(work):
    """New vertices on the sides of working polygons that lie on base edges, where a side is long for
    the spacing at its ends (``s``: the other side at each end in the polygon, the smaller over the
    polygons holding the side): ``n`` pieces of equal length in the metric ``dx / h(x)``, ``h`` the size
    field along it, ``n`` its length in that metric, rounded. Returns the alive polygons holding the
    split sides (sorted ids; none when nothing was split)."""
    p = np.flatnonzero(work.palive)
    work._mark_on_line(np.zeros(0, np.int64))  # (a side between two rows, inside a band: not split)
    # (so neither is a side of a polygon with every corner on lines, between two rows)
    pn, pv = work.pn[p], work.pv[p]
    off = (np.arange(pv.shape[1])[None, :] < pn[:, None]) & ~work.on_line[np.maximum(pv, 0)]
    p = p[off.any(axis=1)]
    pn, pv, pcw, src = work.pn[p], work.pv[p], work.pcw[p], work.psrc[p]
    width = pv.shape[1]
    valid = np.arange(width)[None, :] < pn[:, None]
    nxt = cutpoly._next(pn, width)
    q, i = np.nonzero(valid)  # every slot, and the side from it to the next
    at = q * width + i
    step = np.zeros((2, len(p) * width), np.int64)  # per slot: the one after it, the one before it
    step[0, at] = q * width + nxt[q, i]
    step[1, at] = q * width + np.where(i > 0, i - 1, pn[q] - 1)
    Xf = np.zeros((len(p) * width, 3))
    Xf[at] = work.X(pv[q, i])
    e1 = Xf[step[0, at]] - Xf[at]
    side = np.zeros(len(Xf))
    side[at] = np.sqrt(e1[:, 0] * e1[:, 0] + e1[:, 1] * e1[:, 1] + e1[:, 2] * e1[:, 2])
    # on a side of the initial triangles (a base edge or a quad's diagonal): two face corners hold it
    bits = ((pcw.reshape(-1, 4)[at] != 0) * np.array([1, 2, 4, 8])).sum(axis=1)
    place = np.zeros(len(Xf), np.int64)
    place[at] = np.arange(len(at))
    both = bits | bits[place[step[0, at]]]
    on = ((both & 1) + ((both >> 1) & 1) + ((both >> 2) & 1) + (both >> 3)) <= 2
    at, q = at[on], q[on]
    after, before = step[0, at], step[1, at]
    a, b = pv.reshape(-1)[at], pv.reshape(-1)[after]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    flip = a > b
    s_a, s_b = side[before], side[after]  # the sides before it and after it
    sl, sh = np.where(flip, s_b, s_a), np.where(flip, s_a, s_b)  # the spacing at lo, at hi
    L = side[at]
    order = np.lexsort((hi, lo))
    lo, hi, sl, sh, L, q, flip, at, after = (x[order] for x in (lo, hi, sl, sh, L, q, flip, at, after))
    first = np.r_[True, (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])]
    g = np.flatnonzero(first)
    s_lo, s_hi = np.minimum.reduceat(sl, g), np.minimum.reduceat(sh, g)
    # a point close to a base corner makes a sliver with the corners beyond: not closer than SHORTEST
    s_lo = np.maximum(s_lo, np.where(lo[g] < work.n, SHORTEST, SHORTEST_NEW) * L[g])
    s_hi = np.maximum(s_hi, np.where(hi[g] < work.n, SHORTEST, SHORTEST_NEW) * L[g])
    # (and none shorter than 1.4 of the spacing at its ends: no point, :func:`_graded_splits`)
    keep = ~(work.on_line[lo[g]] & work.on_line[hi[g]]) & (1.4 * np.minimum(s_lo, s_hi) <= L[g])
    grp = np.cumsum(first) - 1
    m = np.flatnonzero(keep[grp])  # (a side shorter than LONG_SIDE of its polygon's longest: short)
    share = np.full(len(lo), np.inf)
    share[m] = L[m] / side.reshape(-1, width).max(axis=1)[q[m]]
    keep &= np.minimum.reduceat(share, g) >= LONG_SIDE
    far = L[g] > REACH_GROW * getattr(work, "grade_scale", np.inf)
    count, uu = _graded_splits(L[g], np.where(keep, s_lo, np.inf), s_hi, np.where(far, GROWTH_FAR, GROWTH))
    if not count.sum():
        return p[:0]
    # only the long sides of their polygons (short ones between close crossings stay whole; each
    # side's splits are its own, so they are made first and dropped where the side is short)
    m = np.flatnonzero((count > 0)[grp])
    share = np.full(len(lo), np.inf)
    share[m] = _share(Xf, side, step, valid, q[m], at[m], after[m], L[m], width)
    short = (count > 0) & ~(np.minimum.reduceat(share, g) >= LONG_SIDE)
    if short.any():
        uu, count = uu[~np.repeat(short, count)], np.where(short, 0, count)
        if not count.sum():
            return p[:0]
    holders = arrays.sorted_unique(p[q[(count > 0)[np.cumsum(first) - 1]]])
    r = np.repeat(g, count)
    cw_a, cw_b = pcw.reshape(-1, 4)[at[r]], pcw.reshape(-1, 4)[after[r]]
    cwlo, cwhi = np.where(flip[r][:, None], cw_b, cw_a), np.where(flip[r][:, None], cw_a, cw_b)
    work._slide = 0.0
    # (no side with both ends on lines is split: the new points lie on no line)
    work._add_vertices(np.arange(len(r)), lo[r], hi[r], uu, src[q[r]], cwlo, cwhi)
    return holders


def _share(Xf, side, step, valid, q, at, after, L, width):
    """(k,) the sides ``at`` -> ``after`` (flat slots of polygons ``q``, lengths ``L``) as parts of their
    polygons: of the longest side, and the polygon's height over it in units of its length over
    :data:`WIDE` (the smaller); 0 beside a corner sharper than :data:`END_ANGLE` (slivers)."""
    host, hq = arrays.unique_inverse(q)
    Xh = Xf.reshape(-1, width, 3)[host]
    d = np.where(valid[host][:, :, None], Xh - Xh[:, :1], 0.0)
    area = 0.5 * np.linalg.norm(np.cross(d[:, :-1], d[:, 1:]).sum(axis=1), axis=1)[hq]
    share = np.minimum(L / side.reshape(-1, width).max(axis=1)[q], 2.0 * area / L**2 / WIDE)
    corner = []
    for s in (at, after):  # the polygon's angle there
        e0, e1 = Xf[step[1, s]] - Xf[s], Xf[step[0, s]] - Xf[s]
        n0 = np.sqrt(e0[:, 0] * e0[:, 0] + e0[:, 1] * e0[:, 1] + e0[:, 2] * e0[:, 2])
        cos = (e0[:, 0] * e1[:, 0] + e0[:, 1] * e1[:, 1] + e0[:, 2] * e1[:, 2]) / np.maximum(
            n0 * side[s], 1e-300
        )
        corner.append(np.arccos(np.clip(cos, -1.0, 1.0)))
    return np.where(np.minimum(*corner) >= END_ANGLE, share, 0.0)


def _graded_splits(L, s0, s1, G):
    """Points splitting segments of lengths ``L`` (g,) whose ends ask for spacings ``s0``, ``s1`` (g,;
    ``s0`` infinite: not split): equal steps of ``F(x) = integral dx / h``, ``h = min(s0 + G x,
    s1 + G (L - x))`` (``G`` = :data:`GROWTH`; trapezoids on 64 steps), as many as ``F(L)`` rounded.
    Returns ``(count (g,), fractions (count.sum(),) in (0, 1), segment by segment, increasing)``."""
    # (h >= min(s0, s1): fewer than 1.5 steps, no point, where L / min(s0, s1) < 1.4)
    g = np.flatnonzero(np.isfinite(s0) & (1.4 * np.minimum(s0, s1) <= L))
    # (nor where F(L) < 1.5 surely: h >= s + G min(x, L - x), s = min(s0, s1), whose 1 / h integrates to
    # 2 / G ln(1 + G L / 2s), and the trapezoids exceed the integral by at most 2 L / 64 s)
    s = np.minimum(s0[g], s1[g])
    g = g[~(2.0 / G[g] * np.log1p(G[g] * L[g] / (2.0 * s)) + L[g] / (32.0 * s) < 1.45)]
    count = np.zeros(len(L), np.int64)
    if not len(g):
        return count, np.zeros(0)
    L, s0, s1, G = L[g, None], s0[g, None], s1[g, None], G[g, None]
    x = np.arange(65.0)[None, :] * (L / 64.0)
    x[:, -1] = L[:, 0]
    h = np.minimum(s0 + G * x, s1 + G * (L - x))
    F = np.zeros((len(g), 65))
    np.cumsum(0.5 * (1.0 / h[:, 1:] + 1.0 / h[:, :-1]) * np.diff(x, axis=1), axis=1, out=F[:, 1:])
    n = np.floor(F[:, -1] + 0.5).astype(np.int64)
    n = np.where(n < 2, 1, n)  # (fewer than two pieces: no point)
    count[g] = n - 1
    r = np.repeat(np.arange(len(g)), n - 1)
    k = arrays.ranges(np.ones(len(g), np.int64), n - 1)
    target = k * F[r, -1] / n[r]
    at = (F[r] <= target[:, None]).sum(axis=1) - 1  # np.interp(target, F[r], x[r]), row by row
    F0, F1, x0, x1 = F[r, at], F[r, at + 1], x[r, at], x[r, at + 1]
    u = np.where(target == F0, x0, (x1 - x0) / (F1 - F0) * (target - F0) + x0)
    return count, u / L[r, 0]


def triangulate_pieces(work, p):
    """Triangulate the working polygons ``p`` into working triangles: a piece of four corners or more
    with new ones with the largest smallest angle (:func:`.cuttri.no_flat_triangulations`) or from a
    centre (:func:`.cutcentre.centre_fans`), the others
    by :func:`.cutpoly.best_fans`."""
    pn, pv = work.pn[p], work.pv[p]
    valid = np.arange(pv.shape[1])[None, :] < pn[:, None]
    has_new = ((pv >= work.n) & valid).any(axis=1) & (pn >= 4)
    tris = []  # (ids (t, 3), corner weights (t, 3, 4), piece (t,))
    r = np.flatnonzero(has_new)
    bucket = np.searchsorted(BUCKETS, pn[r])  # (one dynamic programme for all pieces of a bucket)
    done, parts = [], []
    for b in np.unique(bucket).tolist():
        rw = r[bucket == b]
        kw = pn[rw]
        ids = pv[rw, : int(kw.max())]
        P = work.X(np.where(ids >= 0, ids, ids[:, :1]).reshape(-1)).reshape(len(rw), ids.shape[1], 3)
        T = no_flat_triangulations(P, kw)  # (m, w - 2, 3), -1 past each piece's kw - 2
        parts.append((rw, ids, T))
        cand = np.flatnonzero(_wide(work, P) & (kw >= CENTRE_MIN)) if ids.shape[1] >= CENTRE_MIN else rw[:0]
        done.append((cand, _floor(P[cand], T[cand]) if len(cand) else None))
    pieces = np.concatenate([rw[c] for (rw, _, _), (c, _) in zip(parts, done)]) if parts else r[:0]
    if len(pieces):  # the wide pieces fanned from centres where the fan keeps the smallest angle
        fanned, *made = centre_fans(
            work, p[pieces], pn[pieces], np.concatenate([f for c, f in done if len(c)])
        )
        tris.append(tuple(made))
        fanned = np.sort(pieces[fanned])
    else:
        fanned = pieces
    for rw, ids, T in parts:  # the others as the dynamic programme triangulated them
        rest = ~arrays.in_sorted(rw, fanned)
        if not rest.any():
            continue
        Tr, owner = T[rest], p[rw[rest]]
        real = Tr[:, :, 0] >= 0
        Tc = np.maximum(Tr, 0).reshape(len(Tr), -1)
        tv = np.take_along_axis(ids[rest], Tc, axis=1).reshape(Tr.shape)[real]
        tcw = work.pcw[owner[:, None], Tc].reshape(Tr.shape + (4,))[real]
        tris.append((tv, tcw, np.broadcast_to(owner[:, None], real.shape)[real]))
    f = np.flatnonzero(~has_new)
    if len(f):
        tv, tcw, owner = cutpoly.best_fans(work.X, work.pv[p[f]], work.pn[p[f]], work.pcw[p[f]])
        tris.append((tv, tcw, p[f][owner]))
    if not tris:
        return
    tv = np.concatenate([t[0] for t in tris])
    owner = np.concatenate([t[2] for t in tris])
    order = np.argsort(owner, kind="stable")
    tv, tcw, owner = tv[order], np.concatenate([t[1] for t in tris])[order], owner[order]
    work._append_tris(tv, work.psrc[owner], tcw, work.pinit[owner])


BUCKETS = (4, 6, 8, 12, 16, 24, 48)  # the pieces' corner counts triangulated together (at most cutpoly.K)
WIDE_PIECE = 0.5  # nor pieces narrower than this (twice the area over the longest side squared)
CENTRE_MIN = 5  # pieces of this many corners or more are fanned from a centre (:mod:`.cutcentre`)
FLOOR = np.radians(1.1)  # nor when its fan's smallest angle is below this and the triangulation's


def _floor(P, T):
    """(m,) radians: the smaller of :data:`FLOOR` and the smallest angle of each triangulation ``T``
    (m, w - 2, 3; -1 rows unused) of the pieces ``P`` (m, w, 3): below it a centre fan is refused."""
    m = len(P)
    Tp = P[np.arange(m)[:, None, None], np.maximum(T, 0)]  # (m, w - 2, 3, 3)
    angle = corner_angles(np.ascontiguousarray(Tp.transpose(3, 2, 1, 0)).reshape(3, 3, -1))
    angle = np.where(T[:, :, 0] >= 0, angle.min(axis=1).reshape(-1, m).T, np.inf)
    return np.minimum(angle.min(axis=1), FLOOR)


def _wide(work, P):
    """(m,) bool: which pieces ``P`` (m, w, 3; corner 0 again past their corners) are wide (:data:`WIDE_PIECE`; a slab between two close rows
    is not) and long (a side over :data:`REACH` times the rows' half span: a coarse mesh's piece)."""
    d = P[:, 1:] - P[:, :1]
    area = 0.5 * np.linalg.norm(np.cross(d[:, :-1], d[:, 1:]).sum(axis=1), axis=1)
    side = np.linalg.norm(np.roll(P, -1, axis=1) - P, axis=2).max(axis=1)
    return (2.0 * area / side**2 >= WIDE_PIECE) & (side > REACH * getattr(work, "grade_scale", np.inf))
