"""Erosion factors of a wrinkle: its band, the profile across it, the taper along it, the
combination of several wrinkles, the displacement and the fold-over check.

The paper (Skorkovská et al., ICCS 2017, section 3) fixes only the meaning of the factor:
0 on the wrinkle line and outside the affected area, > 0 beside the line where the skin is
"deposited", the surface moved along its normals by the factor. Everything below is ours.

**Band.** The vertices whose surface distance from the line is at most ``reach`` (the
pipeline uses ``1.1 * width`` plus the longest edge of the faces the line crosses, so that
the graph distance, up to 8 % longer than the true surface distance, never drops a vertex the
profile reaches). Found locally: the vertices whose straight distance to the line is within
``reach`` (k-d tree balls around the line's samples, then the exact distance; a surface path
of length d never leaves the ball of radius d, so they include the band), then a multi-source Dijkstra
(``scipy.sparse.csgraph.dijkstra`` with ``limit``) on that region's face-neighbour graph with a
virtual source joined to the seeds (the corners of the faces the line lies on) by their straight
distance to the line. Parts of the surface that come close in space but are far along it (the
two lips) are not reached by the Dijkstra and stay out. Cost grows with the band, not with the
mesh; ``visited`` counts every candidate the tree returned.

**Across: the profile** ``f(t)``, ``t = d / width`` with ``d`` the straight distance of a band
vertex to the on-surface line (inside a band found by surface distance the two agree to second
order). ``f`` has its maximum 1 (the crest rises by ``depth``), ``f(0) = 0`` with zero slope
(C1 across the line) and ``f = f' = 0`` at ``t >= 1``.

- ``"crease"`` (default): ``f ~ G(t) * B(t)`` normalised to a maximum of 1, with a narrow groove
  ``G(t) = smoothstep(t / groove)`` (``3u^2 - 2u^3``, saturating at ``t = groove``) under a broad
  shoulder ``B(t) = (1 - t^2)^2``. The groove is steep and the outer fall-off gentle and long, so
  a raking light shows one dark line with soft shoulders. A symmetric ``sin^2(pi t)`` (crest at
  width/2, equally steep on both flanks) reads in a render as two separate ridges (methods note,
  part A); with the default ``groove = 0.3`` the crest of "crease" sits at 0.28 width.
- ``"sine"``: ``sin^2(pi t)``, for comparison with the trial in the methods note.
- ``asymmetry`` in [-1, 1]: scales one side down to ``(1 - |asymmetry|) * depth``: > 0 lowers
  the right-hand side, < 0 the left-hand side, "right" as seen from outside the surface looking
  along the line from its first control point to its last. On a forehead line drawn from the
  viewer's left to right, asymmetry > 0 keeps the upper side high (it overhangs the crease).
- ``carve`` in [0, 1] (off by default, the paper found negative factors unrealistic): the line
  itself sinks to ``-carve * depth``, fading out with the groove: ``f - carve * B (1 - G)``.

**Along: the taper.** ``T(a) = smoothstep(min(a, L - a) / tau)`` with ``a`` the arc length of
the closest point of the line and ``tau = clip(taper, width / 2, L / 2)``: zero at both ends
and beyond them (C1), so the crease dies out smoothly; tapers shorter than half the width
would cut it off abruptly and are lengthened.

**Erosion** of one wrinkle: ``e = depth * f(t) * T(a) * side(asymmetry)``, object units.

**Combination.** Several wrinkles: per vertex, the largest of their positive displacements plus
the most negative of their negative ones (``carve``). The result never exceeds the largest
single depth (nor sinks below the deepest single carve); where bands overlap the higher
shoulder wins, so a line crossing another wrinkle's shoulder is filled in there (crossing
creases interrupt each other, as skin does). It does not depend on the wrinkles' order.

**Fold-over.** A displacement folds over when some face touched by it turns by more than
``max_tilt`` (default 80 degrees) from its original orientation: steeper than that the crest
overhangs its own groove on the mesh (at 90 degrees faces flip; on concave skin the normals
converge and crests collide). This covers both causes, a profile too steep for the width
(depth / (groove * width)) and local curvature (depth against the radius of a concave
region). The largest safe depth is found by bisection on the depth scale.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from .. import surface as _s
from ..arrays import dot_rows, sorted_places

PROFILES = ("crease", "sine")


def smoothstep(u):
    """``3u^2 - 2u^3`` of ``u`` clipped to [0, 1] (array in, array out): 0 at 0, 1 at 1, flat at both."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _shape(t, profile, groove):
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0)
    if profile == "sine":
        return np.sin(np.pi * t) ** 2, np.ones_like(t), np.ones_like(t)
    B = (1.0 - t * t) ** 2
    G = smoothstep(t / groove)
    return G * B, G, B


@lru_cache(maxsize=64)
def _peak(profile, groove):
    """Crest ``(value, t)`` of the unscaled profile: the best of 4097 samples, then a golden-section
    search between its neighbours (a sampled crest sits below the true one, and dividing by it
    would let the profile exceed 1 between samples: by 7e-6 at groove 0.05)."""
    t = np.linspace(0.0, 1.0, 4097)
    f = _shape(t, profile, groove)[0]
    i = int(np.argmax(f))
    lo, hi = t[max(i - 1, 0)], t[min(i + 1, len(t) - 1)]
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(60):
        a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
        fa, fb = _shape(np.array([a, b]), profile, groove)[0]
        lo, hi = (lo, b) if fa >= fb else (a, hi)
    best = 0.5 * (lo + hi)
    value = float(_shape(np.array([best]), profile, groove)[0][0])
    return (value, float(best)) if value > f[i] else (float(f[i]), float(t[i]))


def profile(t, profile="crease", groove=0.3, carve=0.0):
    """Profile ``f(t)`` across the line, ``t = distance / width`` (any shape): crest value 1."""
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
    f, G, B = _shape(t, profile, groove)
    peak, _ = _peak(profile, groove)
    f = f / peak
    if carve:
        f = f - carve * B * (1.0 - G)
    return np.where(np.asarray(t) < 1.0, f, 0.0)


def crest_position(profile_name="crease", groove=0.3):
    """Where the crest lies, as a fraction of the width."""
    return _peak(profile_name, groove)[1]


def taper_weight(a, length, taper, width):
    """Along-line weight ``T(a)`` (see the module notes); ``a`` arc lengths (any shape)."""
    tau = min(max(float(taper), 0.5 * float(width)), 0.5 * float(length))
    return smoothstep(np.minimum(a, length - a) / max(tau, 1e-300))


class Polyline:
    """Exact closest points on a polyline (m, 3), with a k-d tree of its points for speed."""

    def __init__(self, P):
        self.P = np.asarray(P, dtype=np.float64)
        self.seg = np.diff(self.P, axis=0)
        self.seglen = np.linalg.norm(self.seg, axis=1)
        self.cum = np.concatenate([[0.0], np.cumsum(self.seglen)])
        self.length = float(self.cum[-1])
        self.tree = cKDTree(self.P, leafsize=6)  # (small leaves: faster queries here than the default 16)
        self.max_seg = float(self.seglen.max()) if len(self.seglen) else 0.0
        # per segment, one array per coordinate (gathers of (q, c) candidate tables stay 2-D)
        self._start = [np.ascontiguousarray(self.P[:-1, j]) for j in range(3)]
        self._dir = [np.ascontiguousarray(self.seg[:, j]) for j in range(3)]
        self._len2 = np.maximum(self.seglen * self.seglen, 1e-300)
        self._tangent = self.seg / np.maximum(self.seglen, 1e-300)[:, None]

    def centres(self, spacing):
        """Points of the line at most ``spacing`` apart along it (plus both ends): ``(C (c, 3), gap)``.

        ``gap`` is the largest arc length between consecutive centres: every point within ``r``
        of the line is within ``r + gap / 2`` of a centre (a few balls cover the line's
        neighbourhood instead of one ball per sample).
        """
        steps = np.floor(self.cum / max(spacing, 1e-300)).astype(np.int64)
        keep = np.flatnonzero(np.r_[True, steps[1:] != steps[:-1]])
        keep = np.union1d(keep, [len(self.P) - 1])
        return self.P[keep], float(np.diff(self.cum[keep]).max(initial=0.0))

    def closest(self, X, near=None):
        """For points ``X`` (q, 3): ``(dist, foot (q, 3), arc (q,), tangent (q, 3))``.

        Candidates are the segments next to the 3 nearest polyline points; a segment can only
        hold the closest point if one of its ends is within ``d + seg/2`` so this is exact for
        evenly sampled lines (the wrinkle lines are resampled evenly). ``near`` (q, 3): those 3
        nearest points (ids, nearest first) when the caller knows them (:class:`NearestTracker`).
        """
        return self.closest_of_segments(*self.nearest(X, near))

    def nearest(self, X, near=None):
        """For points ``X`` (q, 3) (``near`` as in :meth:`closest`): ``(s (q,), u (q,), d2 (q,))``,
        the segment holding the closest point, its parameter along it in [0, 1] and the squared
        distance (the parts :meth:`closest` is made of)."""
        X = np.asarray(X, dtype=np.float64)
        q, m = len(X), len(self.P)
        k = min(3, m)
        if near is None:
            _, near = self.tree.query(X, k=k)
        near = np.asarray(near, dtype=np.int64).reshape(q, k)
        cand = np.clip(np.concatenate([near - 1, near], axis=1), 0, m - 2)  # (q, 2k) segment ids
        # coordinate by coordinate on (q, 2k) tables (np.take: cheaper than fancy indexing):
        # X - start, the foot parameter u, X - foot
        x = [X[:, j, None] - np.take(self._start[j], cand) for j in range(3)]
        dj = [np.take(self._dir[j], cand) for j in range(3)]
        u = np.clip((x[0] * dj[0] + x[1] * dj[1] + x[2] * dj[2]) / np.take(self._len2, cand), 0.0, 1.0)
        g = [x[j] - u * dj[j] for j in range(3)]
        d2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2]
        flat = np.arange(0, q * 2 * k, 2 * k) + np.argmin(d2, axis=1)
        return np.take(cand, flat), np.take(u, flat), np.take(d2, flat)

    def closest_of_segments(self, s, ub, d2):
        """:meth:`closest` from the parts :meth:`nearest` gives."""
        foot = np.take(self.P, s, axis=0) + ub[:, None] * np.take(self.seg, s, axis=0)
        tangent = np.take(self._tangent, s, axis=0)
        return np.sqrt(d2), foot, np.take(self.cum, s) + ub * np.take(self.seglen, s), tangent

    def end_tangents(self):
        """``(t0, t1)`` (3,) unit directions of the first and the last segment."""
        return self.seg[0] / max(self.seglen[0], 1e-300), self.seg[-1] / max(self.seglen[-1], 1e-300)

    def past_ends(self, X):
        """(q,) how far the points ``X`` (q, 3) lie beyond the plane across either end of the line
        (along its end tangents; negative between the two planes)."""
        t0, t1 = self.end_tangents()
        return np.maximum(dot_rows(self.P[0] - X, t0), dot_rows(X - self.P[-1], t1))

    def tracker(self):
        """A :class:`NearestTracker` of this line (for points that move a little between calls)."""
        return NearestTracker(self)

    def closest_of(self, V, verts):
        """:meth:`closest` of the mesh vertices ``verts`` (sorted ids, positions ``V``), remembered:
        later calls look up the vertices already asked for (the band's candidates, its seeds, its
        vertices for the factors) instead of computing them again. The same values as
        :meth:`closest` (each point's result depends on that point alone). Remembered per
        positions array object: ``V`` must not change in place between calls (the band search
        and the factors of one :func:`~.wrinkles.plan_wrinkle_aging` call use one line each)."""
        verts = np.asarray(verts, dtype=np.int64)
        known = getattr(self, "_known", None)
        if known is None or known[0] is not V or not len(known[1]):  # remembered per positions array
            out = self.closest(np.take(V, verts, axis=0))
            self._known = (V, verts, out)
            return out
        _, ids, res = known
        pos, hit = sorted_places(ids, verts)
        if hit.all():
            return tuple(np.take(r, pos, axis=0) for r in res)
        miss = verts[~hit]
        new = self.closest(np.take(V, miss, axis=0))
        out = []
        for r, w in zip(res, new):
            o = np.empty((len(verts),) + r.shape[1:])
            o[hit] = np.take(r, pos[hit], axis=0)
            o[~hit] = w
            out.append(o)
        allv = np.concatenate([ids, miss])
        order = np.argsort(allv, kind="stable")
        self._known = (V, allv[order], tuple(np.concatenate([r, w])[order] for r, w in zip(res, new)))
        return tuple(out)


class NearestTracker:
    """The 3 nearest points of a :class:`Polyline` for the same rows of points called again after a
    small move (a root search along fixed sides): ``tracker(X (q, 3)) -> near (q, 3)``, what
    ``line.tree.query(X, k=3)`` gives, without the query where it cannot have changed.

    A row's last query also gave its 4th nearest point; while the row has moved by ``delta`` from
    where it was queried, every distance changed by at most ``delta``, so the 3 nearest (and their
    order) stay while each gap between the 4 distances exceeds ``2 delta`` (with a margin for
    rounding). A row with a tie among them, or another number of rows, is queried again."""

    def __init__(self, line):
        self.line = line
        self.X0 = self.near = self.room = None

    def __call__(self, X):
        tree = self.line.tree
        if len(self.line.P) < 4:
            return np.asarray(tree.query(X, k=min(3, len(self.line.P)))[1], np.int64).reshape(len(X), -1)
        if self.X0 is None or len(self.X0) != len(X):
            self.X0, self.near, self.room = X.copy(), np.zeros((len(X), 3), np.int64), np.full(len(X), -1.0)
            again = np.arange(len(X))
        else:
            d = X - self.X0
            again = np.flatnonzero(~(self.room > 2.0 * np.sqrt(np.einsum("ij,ij->i", d, d))))
        if len(again):
            dist, near = tree.query(X[again], k=4)
            gaps = np.diff(dist, axis=1)
            room = gaps.min(axis=1) - 1e-9 * dist[:, 3]
            tie = np.flatnonzero(~(room > 0))
            near = np.asarray(near[:, :3], np.int64)
            if len(tie):  # the order of equal distances: as a query of 3 gives it
                near[tie] = tree.query(X[again[tie]], k=3)[1]
            self.X0[again], self.near[again], self.room[again] = X[again], near, room
        return self.near.copy()


def band(surface, line, seed_faces, reach):
    """Vertices within surface distance ``reach`` of ``line`` (a :class:`Polyline`).

    ``seed_faces``: faces the line lies on (its sample faces). Returns ``(verts (b,) int64
    sorted, dist (b,) surface distance estimate, visited)``; see the module notes.
    """
    V = surface.V
    seeds = _s.unique_ints(_s.face_corners(surface, np.unique(seed_faces))[1], surface.n)
    centres, gap = line.centres(0.5 * reach)
    region, visited = _s.ball_region(
        surface, centres, reach + 0.5 * gap, lambda nb: line.closest_of(V, nb)[0] <= reach
    )
    region = np.union1d(region, seeds)
    r = len(region)
    lo, hi, gw = _s.local_graph_edges(surface, region)
    d_seed = line.closest_of(V, seeds)[0]
    mark = _s.local_index(surface, region)
    ls = mark[seeds]
    _s.release(surface, region)
    src = r
    full = sparse.csr_matrix(
        (
            np.concatenate([gw, gw, np.maximum(d_seed, 1e-300)]),
            (np.concatenate([lo, hi, np.full(len(ls), src)]), np.concatenate([hi, lo, ls])),
        ),
        shape=(r + 1, r + 1),
    )
    dist = dijkstra(full, directed=True, indices=src, limit=reach)[:r]
    ok = dist <= reach
    verts, dist = region[ok], dist[ok]
    order = np.argsort(verts)
    return verts[order], dist[order], visited


def wrinkle_erosion(
    X,
    N,
    line,
    *,
    depth,
    width,
    taper,
    profile_name="crease",
    groove=0.3,
    asymmetry=0.0,
    carve=0.0,
    return_distance=False,
    closest=None,
):
    """Erosion (displacement length, object units) of one wrinkle at points ``X`` (q, 3).

    ``N`` (q, 3) unit normals at ``X`` (used only to tell the two sides apart), ``line`` a
    :class:`Polyline` on the surface. Returns (q,) float64, zero at distance >= width (and,
    with ``return_distance``, also the (q,) distances to the line). ``closest``: the result of
    ``line.closest(X)`` when already known.
    """
    X = np.asarray(X, dtype=np.float64)
    if len(X) == 0:
        return (np.zeros(0), np.zeros(0)) if return_distance else np.zeros(0)
    d, foot, arc, tangent = line.closest(X) if closest is None else closest
    t = d / width
    f = profile(t, profile_name, groove, carve)
    T = taper_weight(arc, line.length, taper, width)
    e = depth * f * T
    if asymmetry:
        left = np.einsum("ij,ij->i", np.cross(N, tangent), X - foot) > 0
        scale = np.where(left, 1.0 - max(-asymmetry, 0.0), 1.0 - max(asymmetry, 0.0))
        e = e * scale
    e[t >= 1.0] = 0.0
    return (e, d) if return_distance else e


def combine(parts, n):
    """Combine per-wrinkle erosions into one (n,) array; see the module notes.

    ``parts``: iterable of ``(verts (q,) int, erosion (q,))``. Touches only the given rows
    (plus one allocation of the result).
    """
    out = np.zeros(n)
    lows = []
    for verts, e in parts:
        verts = np.asarray(verts, dtype=np.int64)
        e = np.asarray(e, dtype=np.float64)
        if len(verts) < 2 or (verts[1:] > verts[:-1]).all():  # distinct rows: no ufunc.at (slow) needed
            out[verts] = np.maximum(out[verts], np.maximum(e, 0.0))
        else:
            np.maximum.at(out, verts, np.maximum(e, 0.0))
        if (e < 0).any():
            lows.append((verts, e))
    if lows:
        lo = np.zeros(n)
        for verts, e in lows:
            np.minimum.at(lo, verts, np.minimum(e, 0.0))
        out += lo
    return out


def displace(V, normals, erosion, *, vertices=None, out=None):
    """``V + erosion[:, None] * normals`` (n, 3).

    With ``out`` (may be ``V`` itself) only the rows ``vertices`` (default: where erosion is
    non-zero) are written, so the cost follows the displaced part, not the mesh.
    """
    V = np.asarray(V, dtype=np.float64)
    erosion = np.asarray(erosion, dtype=np.float64)
    if out is None:
        return V + erosion[:, None] * normals
    if vertices is None:
        vertices = np.flatnonzero(erosion)
    out[vertices] = V[vertices] + erosion[vertices, None] * normals[vertices]
    return out


def face_tilt(X, Xd, face_verts, face_starts):
    """Angle (degrees) each face turns between positions ``X`` and displaced ``Xd``."""
    from ..mesh import face_normals

    n0 = face_normals(X, face_verts, face_starts, normalize=False)
    n1 = face_normals(Xd, face_verts, face_starts, normalize=False)
    num = np.einsum("ij,ij->i", n0, n1)
    den = np.linalg.norm(n0, axis=1) * np.linalg.norm(n1, axis=1)
    c = np.where(den > 0, num / np.where(den > 0, den, 1.0), -1.0)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def max_safe_scale(X, N, e, face_verts, face_starts, max_tilt=80.0, iterations=30):
    """Largest ``s`` in [0, 1] with every face tilting at most ``max_tilt`` under ``s * e``.

    ``X`` (q, 3) positions, ``N`` (q, 3) normals, ``e`` (q,) erosion, faces over local indices.
    Returns ``(scale, worst_tilt_at_full_depth)``; scale 1.0 when the full depth is safe.
    """
    from ..mesh import corner_next, newell_sums

    fv = np.asarray(face_verts, dtype=np.int64)
    starts = np.asarray(face_starts, dtype=np.int64)
    if len(starts) < 2:
        return 1.0, 0.0
    a, b = fv, np.take(fv, corner_next(starts))
    first = starts[:-1]
    # coordinate by coordinate (1-D gathers by np.take; the same products and sums as a row-wise
    # cross product), only the faces' own vertices
    XT = np.ascontiguousarray(X.T)  # (np.take copies a strided column before gathering)
    A = [np.take(c, a) for c in XT]
    B = [np.take(c, b) for c in XT]
    D = [
        e * c for c in np.ascontiguousarray(N.T)
    ]  # per vertex, then gathered: the same products as per corner
    dA = [np.take(c, a) for c in D]
    dB = [np.take(c, b) for c in D]

    def newell(A, B):  # face normals by Newell's sum of corner cross products, as face_tilt
        return newell_sums(A, B, first)

    n0 = newell(A, B)
    len0 = np.sqrt(n0[0] * n0[0] + n0[1] * n0[1] + n0[2] * n0[2])

    def worst(s):  # largest face tilt (degrees) under s * e
        if s != 1.0:  # (1.0 * x == x: skip the products at full depth)
            n1 = newell([A[j] + s * dA[j] for j in range(3)], [B[j] + s * dB[j] for j in range(3)])
        else:
            n1 = newell([A[j] + dA[j] for j in range(3)], [B[j] + dB[j] for j in range(3)])
        den = len0 * np.sqrt(n1[0] * n1[0] + n1[1] * n1[1] + n1[2] * n1[2])
        num = n0[0] * n1[0] + n0[1] * n1[1] + n0[2] * n1[2]
        c = np.where(den > 0, num / np.where(den > 0, den, 1.0), -1.0)
        return float(np.degrees(np.arccos(np.clip(c.min(initial=1.0), -1.0, 1.0))))

    full = worst(1.0)
    if full <= max_tilt:
        return 1.0, full
    lo, hi = 0.0, 1.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if worst(mid) <= max_tilt:
            lo = mid
        else:
            hi = mid
    return lo, full
