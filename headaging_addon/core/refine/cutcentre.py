"""Centre points for the long pieces of a cut refinement's transition (:mod:`.cutgrade`).

A piece beside a wrinkle band (between its last row and its faces' rims, or a face of the transition
ring) has many close new corners along one side and few far ones; any triangulation of its corners
alone spans it with triangles as long as the piece is wide, whose planes lean from the skin's normal
(a chord under a curved surface). A new vertex inside it, at its area centroid, with the piece fanned
from there, halves those spans. The vertex lies inside one base face: its weights are the centroid's
over that face's corners (the corners' weights summed with the centroid's coefficients), so the plan
keeps every new vertex a weighted sum of base vertices.
"""

from __future__ import annotations

import numpy as np

from .faces import corner_angles

SPOKE = 1.5  # a spoke longer than this times the piece's median spoke is split at its middle


def centroid_coefficients(P, k):
    """(m, k) coefficients of the area centroid of the convex polygons ``P`` (m, k, 3) over their
    corners (summing to 1): the fan triangles from corner 0, each its area times a third per corner."""
    d = P[:, 1:] - P[:, :1]
    c = np.cross(d[:, :-1], d[:, 1:])  # (m, k - 2, 3): twice the fan triangles' vector areas
    normal = c.sum(axis=1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    area = np.einsum("mtc,mc->mt", c, normal)  # (m, k - 2), signed along the polygon's normal
    w = np.zeros((len(P), k))
    w[:, 0] = area.sum(axis=1)
    w[:, 1:-1] += area
    w[:, 2:] += area
    return w / (3.0 * np.maximum(area.sum(axis=1), 1e-300))[:, None]


def add_inside(work, src, X, cw):
    """Append new vertices inside base faces ``src`` (m,) at ``X`` (m, 3) with weights ``cw`` (m, 4)
    over those faces' corners (no carrier edge); returns their ids."""
    m = len(src)
    first = work.n + len(work.pos)
    none2 = np.full((m, 2), -1, np.int64)
    zero = np.zeros(m)
    work.pos = np.concatenate([work.pos, X])
    work.par = np.concatenate([work.par, none2])
    work.carrier = np.concatenate([work.carrier, none2])
    work.u, work.cs = np.concatenate([work.u, zero]), np.concatenate([work.cs, zero])
    work.cs_lo, work.cs_hi = np.concatenate([work.cs_lo, zero]), np.concatenate([work.cs_hi, zero])
    work.face = np.concatenate([work.face, src])
    work.fcw = np.concatenate([work.fcw, cw])
    work.fcw_lo, work.fcw_hi = np.concatenate([work.fcw_lo, cw]), np.concatenate([work.fcw_hi, cw])
    work.slide = np.concatenate([work.slide, zero])
    return np.arange(first, first + m)


def centre_fans(work, pieces, pn, floor):
    """Fan the polygons ``pieces`` (``pn`` (m,) corners each) from new vertices at their area centroids;
    a spoke to a base corner longer than :data:`SPOKE` times the piece's median spoke is split at its
    middle by another. A piece whose fan's smallest angle would be below ``floor`` (m,) radians is
    left alone. Returns ``(done (m,) bool, ids (t, 3), corner weights (t, 3, 4), piece (t,))``."""
    m, k = len(pieces), int(pn.max())
    valid = np.arange(k)[None, :] < pn[:, None]
    ids, cw = work.pv[pieces, :k], work.pcw[pieces, :k]
    P = work.X(np.where(valid, ids, ids[:, :1]).reshape(-1)).reshape(m, k, 3)  # (corner 0 past pn)
    w = centroid_coefficients(P, k)
    C = np.einsum("mk,mkc->mc", w, P)
    spoke = np.linalg.norm(P - C[:, None], axis=2)
    srt = np.sort(np.where(valid, spoke, np.inf), axis=1)
    rows = np.arange(m)
    median = 0.5 * (srt[rows, (pn - 1) // 2] + srt[rows, pn // 2])
    split = (spoke > SPOKE * median[:, None]) & (ids < work.n) & valid
    # local places: the corners 0 .. k - 1, the centre k, the middle of spoke j at k + 1 + j
    loc = np.concatenate([P, C[:, None], 0.5 * (C[:, None] + P)], axis=1)
    tri, keep = _wedges(k, split, pn)
    T = loc[rows[:, None, None], tri]  # (m, t, 3, 3)
    angle = corner_angles(np.ascontiguousarray(T.transpose(3, 2, 1, 0)).reshape(3, 3, -1))
    angle = np.where(keep, angle.min(axis=1).reshape(-1, m).T, np.inf).min(axis=1)
    done = angle >= floor
    if not done.any():
        return done, np.zeros((0, 3), np.int64), np.zeros((0, 3, 4)), pieces[:0]
    pieces, ids, cw, w, split, tri, keep = (x[done] for x in (pieces, ids, cw, w, split, tri, keep))
    ccw = np.einsum("mk,mkf->mf", w, cw)
    src = work.psrc[pieces]
    gid = np.concatenate([ids, np.full((len(pieces), k + 1), -1, np.int64)], axis=1)
    gcw = np.concatenate([cw, ccw[:, None], 0.5 * (ccw[:, None] + cw)], axis=1)
    gid[:, k] = add_inside(work, src, C[done], ccw)
    q, j = np.nonzero(split)
    if len(q):
        gid[q, k + 1 + j] = add_inside(work, src[q], loc[done][q, k + 1 + j], gcw[q, k + 1 + j])
    r = np.arange(len(pieces))[:, None, None]
    return done, gid[r, tri][keep], gcw[r, tri][keep], np.broadcast_to(pieces[:, None], keep.shape)[keep]


def _wedges(k, split, pn):
    """Local triangles (m, 3 k, 3) and which exist (m, 3 k) of the fans of :func:`centre_fans`: per
    corner a (of ``pn``), next b, the wedge C, [ma], a, b, [mb] (ma: the middle of spoke C-a where
    split)."""
    m = len(split)
    a = np.broadcast_to(np.arange(k), (m, k))
    b = np.where(a + 1 < pn[:, None], a + 1, 0)
    sa, sb = split, split[np.arange(m)[:, None], b]
    c = np.full((m, k), k)
    inner = np.where(sa, k + 1 + a, c)
    mb = k + 1 + b
    # C-b split: (a, b, mb), (inner, a, mb), and (C, ma, mb) when C-a is too; else (inner, a, b), and
    # (C, ma, b) when C-a is split
    t1 = np.where(sb[:, :, None], np.stack([a, b, mb], 2), np.stack([inner, a, b], 2))
    t2 = np.stack([inner, a, mb], axis=2)
    t3 = np.stack([c, inner, np.where(sb, mb, b)], axis=2)
    tri = np.stack([t1, t2, t3], axis=2).reshape(m, 3 * k, 3)
    valid = a < pn[:, None]
    keep = np.stack([valid, sb & valid, sa & valid], axis=2).reshape(m, 3 * k)
    return tri, keep
