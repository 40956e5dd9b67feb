"""The line of a wrinkle: control points snapped to the surface, joined by smooth surface paths.

Design (Skorkovská et al. 2017 only say "the user picks the endpoints"; the rest is ours):

1. **Control points.** Either vertex indices or free points in object space. A free point
   snaps to the closest point of the surface (candidates: the faces around its 8 nearest
   vertices). A point farther from the surface than ``tolerance`` is refused; the default
   tolerance is the larger of the wrinkle width and twice the mesh's median edge length.
   Consecutive points closer than 5 % of the median edge length are "coincident" (the
   line would have no direction) and refused.
2. **Surface path.** Between consecutive points, a shortest path on the *face-neighbour
   graph*: vertices sharing a face are joined by their straight distance (the four edges and
   the two diagonals of a quad), and the snapped points join the corners of their faces. Each
   step lies across one face, so the path stays on the surface; the diagonals make it turn in
   45 degree rather than 90 degree steps. The search is local: only vertices inside the
   ellipsoid ``|v - a| + |v - b| <= k |a - b| + 2 h`` (h = the longest edge of the two end
   faces; found with the k-d tree) take part, with k = 1.1, then 1.5, 2.5 and 4 when no path short enough is found there.
   Any path of length up to k |a - b| lies inside that ellipsoid, so the result is the exact
   shortest graph path. No path within k = 4 means the points are on different connected parts
   (checked then, and named) or the surface between them is a long detour (refused too).
3. **Smoothing on the surface.** The joined path is shortened coarse to fine
   (:func:`smooth_on_surface`): resampled at 1/4, 1/8, ... of its shortest stretch between
   control points down to ``spacing`` (default: the median step of the graph path), and
   at each level 12 steps of ``p_i += 0.5 (mid(p_{i-1}, p_{i+1}) - p_i)`` with the control
   points pinned, each step followed by a projection back onto the surface: onto the plane of
   the point's face, and every 6th step exactly onto the closest surface point, searched
   ring by ring from the face the point was on until its face stops changing (so it walks
   across faces but never jumps to another part of the surface). A new sample of a level
   first walks the same way by face centroids (to the face of its ring whose centroid is
   nearest, a cheap step), so that the exact search starts near where it ends. This is a discrete
   curve-shortening flow: the coarse levels straighten the graph path's overall bends, the
   fine ones its zig-zag, and a path between two control points tends to the surface
   geodesic that the graph path approximated. The projections use tables built once per
   line for the faces around the graph path and the straight chords between the control
   points, grown as points walk off them (:class:`_Projector`); they give bit for bit what a
   fresh search around each point's face gives, in less time.
4. **Through interior control points** the stretches would meet at a corner; a Hermite blend
   (:func:`round_controls`) bends each stretch so the line passes every control point with
   one tangent (the mean of the incoming and outgoing directions): C1 along its whole length.

All lengths are in object units; nothing depends on the mesh's scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import dijkstra

from .. import surface as _s
from ..arrays import in_sorted
from .projector import _face_planes, _project, _Projector  # noqa: F401 (_face_planes: tests, bench)
from .spec import WrinkleError, check_controls

DETOURS = (1.1, 1.5, 2.5, 4.0)
COINCIDENT_FRACTION = 0.05


@dataclass
class WrinklePath:
    """A wrinkle line on the surface, as :func:`wrinkle_path` returns it."""

    points: np.ndarray  # (m, 3) float64 polyline on the surface, object units
    faces: np.ndarray  # (m,) int64, the face each point lies on
    controls: np.ndarray  # (c,) int64, index in ``points`` of every control point
    graph_points: np.ndarray  # (g, 3) the unsmoothed face-neighbour path (for comparison)
    visited: int  # vertices examined by the path searches
    # the projection tables built for this line (a cache: later projections near it reuse them)
    projector: object = field(default=None, repr=False, compare=False)

    @property
    def length(self):
        """Length of the polyline (object units)."""
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


def tangential_turning(surface, P, faces):
    """Total turning (radians) of ``P`` within the surface: each bend measured in the plane of
    the face the point lies on, so the surface's own curvature does not count (0 for a geodesic)."""
    N, _ = _face_planes(surface, np.asarray(faces[1:-1], dtype=np.int64))
    d_in, d_out = P[1:-1] - P[:-2], P[2:] - P[1:-1]
    d_in = d_in - np.einsum("ij,ij->i", d_in, N)[:, None] * N
    d_out = d_out - np.einsum("ij,ij->i", d_out, N)[:, None] * N
    ok = (np.linalg.norm(d_in, axis=1) > 0) & (np.linalg.norm(d_out, axis=1) > 0)
    d_in, d_out = d_in[ok], d_out[ok]
    c = np.einsum("ij,ij->i", d_in, d_out) / (np.linalg.norm(d_in, axis=1) * np.linalg.norm(d_out, axis=1))
    return float(np.arccos(np.clip(c, -1.0, 1.0)).sum())


def snap_controls(surface, points=None, vertices=None, *, tolerance=None, name="wrinkle"):
    """Control points on the surface: ``(Q (c, 3), faces (c,))``.

    Give exactly one of ``points`` (c, 3) or ``vertices`` (c,) ints. See the module notes
    for the tolerance and the coincidence rule.
    """
    P, idx = check_controls(points, vertices, name=name, n_verts=surface.n)
    if idx is not None:
        counts = surface.vf_indptr[idx + 1] - surface.vf_indptr[idx]
        if (counts == 0).any():
            raise WrinkleError(f"wrinkle '{name}': vertex {int(idx[counts == 0][0])} is on no face")
        Q, faces = surface.V[idx].copy(), surface.vf_faces[surface.vf_indptr[idx]]
    else:
        tol = 2.0 * surface.edge_length if tolerance is None else float(tolerance)
        Q, faces, dist = _s.snap_points(surface, P)
        far = dist > tol
        if far.any():
            i = int(np.flatnonzero(far)[0])
            raise WrinkleError(
                f"wrinkle '{name}': control point {i + 1} {P[i].tolist()} is {dist[i]:.4g} units off "
                f"the surface (tolerance {tol:.4g})"
            )
    gaps = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    close = gaps < COINCIDENT_FRACTION * surface.edge_length
    if close.any():
        i = int(np.flatnonzero(close)[0])
        raise WrinkleError(f"wrinkle '{name}': control points {i + 1} and {i + 2} coincide on the surface")
    return Q, np.asarray(faces, dtype=np.int64)


def _face_vertices(surface, f):
    fs = surface.face_starts
    return surface.face_verts[fs[f] : fs[f + 1]]


def graph_path(surface, a, fa, b, fb, *, name="wrinkle"):
    """Shortest face-neighbour path from point ``a`` on face ``fa`` to ``b`` on ``fb``.

    Returns ``(P (g, 3), faces (g,), visited)``: ``a``, the vertices on the way, ``b``; the
    face of each vertex is one of the faces the path crosses next to it.
    """
    if fa == fb:
        return np.stack([a, b]), np.array([fa, fb], dtype=np.int64), 0
    va, vb = _face_vertices(surface, fa), _face_vertices(surface, fb)
    V = surface.V
    straight = float(np.linalg.norm(b - a))
    h = max(_longest_side(V.take(va, axis=0)), _longest_side(V.take(vb, axis=0)))
    visited = 0
    for k in DETOURS:
        bound = k * straight + 2.0 * h
        # the ellipsoid's vertices: those of its bounding ball (sorted by the k-d tree) that pass
        # the exact test (what _s.ball_region gives, without a second sort)
        ball = surface.tree.query_ball_point(0.5 * (a + b), 0.5 * bound, return_sorted=True)
        cand = np.array(ball, dtype=np.int64)
        seen = len(cand)
        region = cand[_near_both(V.take(cand, axis=0), a, b, bound)]
        ends = np.concatenate([va, vb])
        if not in_sorted(ends, region).all():
            region = np.union1d(region, ends)  # (the ellipsoid holds them, up to rounding)
        visited += seen
        r = len(region)
        lo, hi, gw = _s.local_graph_edges(surface, region)
        mark = _s.local_index(surface, region)
        la, lb = mark[va], mark[vb]
        _s.release(surface, region)
        keep_b = lb >= 0
        if not keep_b.any():
            continue
        src, dst = r, r + 1
        rows = np.concatenate([np.full(len(va), src), lb[keep_b]])
        cols = np.concatenate([la, np.full(int(keep_b.sum()), dst)])
        w = np.concatenate([_s.row_norms(V[va] - a), _s.row_norms(V[vb[keep_b]] - b)])
        w = np.maximum(w, 1e-300)
        full = sparse.csr_matrix(
            (np.concatenate([gw, gw, w]), (np.concatenate([lo, hi, rows]), np.concatenate([hi, lo, cols]))),
            shape=(r + 2, r + 2),
        )
        dist, pred = dijkstra(full, directed=True, indices=src, return_predecessors=True, limit=bound)
        if not np.isfinite(dist[dst]) or dist[dst] > k * straight:
            if np.isfinite(dist[dst]) and k == DETOURS[-1]:
                break
            continue
        chain = []
        node = pred[dst]
        while node != src:
            chain.append(node)
            node = pred[node]
        verts = region[np.array(chain[::-1], dtype=np.int64)]
        P = np.concatenate([a[None], V[verts], b[None]])
        faces = np.concatenate([[fa], surface.vf_faces[surface.vf_indptr[verts]], [fb]])
        return P, faces.astype(np.int64), visited
    labels = surface.component_labels()
    if labels[va[0]] != labels[vb[0]]:
        raise WrinkleError(f"wrinkle '{name}': control points lie on different connected parts of the mesh")
    raise WrinkleError(
        f"wrinkle '{name}': the surface path between two control points is more than "
        f"{DETOURS[-1]:g} times their straight distance (add control points along the way)"
    )


def _longest_side(X):
    """The longest side of the polygon with corners ``X`` (k, 3)."""
    return float(np.maximum.reduce(_s.row_norms(X - np.concatenate([X[-1:], X[:-1]]))))


def _near_both(X, a, b, bound):
    """``|x - a| + |x - b| <= bound`` for the rows of ``X``: the path search's ellipsoid."""
    return _s.row_norms(X - a) + _s.row_norms(X - b) <= bound


def _median(x):
    """``np.median`` of a 1-d array (the same value: the middle one, or the mean of the two)."""
    x = np.sort(x)
    n = len(x)
    return float(x[n // 2]) if n % 2 else float((x[n // 2 - 1] + x[n // 2]) / 2)


def _resample(P, faces, pinned, spacing):
    """Uniform arc-length resampling of each stretch between pinned points (kept exactly)."""
    out_p, out_f, out_pin = [P[:1]], [faces[:1]], [np.ones(1, bool)]
    pins = pinned.nonzero()[0]
    for s, e in zip(pins[:-1].tolist(), pins[1:].tolist()):
        seg = P[s : e + 1]
        step = _s.row_norms(seg[1:] - seg[:-1])
        cum = np.concatenate([[0.0], np.cumsum(step)])
        n = max(1, int(np.ceil(cum[-1] / spacing - 1e-9)))
        t = np.arange(1.0, n) * (cum[-1] / n)  # np.linspace(0, cum[-1], n + 1)[1:-1], the same values
        j = np.minimum(np.maximum(cum.searchsorted(t, side="right") - 1, 0), len(step) - 1)
        sj = step[j]
        u = np.where(sj > 0, (t - cum[j]) / np.where(sj > 0, sj, 1.0), 0.0)
        a = seg[j]
        pts = a + u[:, None] * (seg[j + 1] - a)
        out_p += [pts, P[e : e + 1]]
        out_f += [faces[s + j + (u > 0.5)], faces[e : e + 1]]
        out_pin += [np.zeros(len(pts), bool), np.ones(1, bool)]
    return np.concatenate(out_p), np.concatenate(out_f).astype(np.int64), np.concatenate(out_pin)


def smooth_on_surface(
    surface, P, faces, pinned, spacing, iterations=12, step=0.5, exact_every=6, *, projector=None
):
    """Coarse-to-fine curve shortening on the surface with ``pinned`` points fixed.

    Levels: the line is resampled at 1/4, 1/8, ... of its shortest stretch between pinned
    points, down to ``spacing``; at each level ``iterations`` steps of
    ``p_i += step * (mid(p_{i-1}, p_{i+1}) - p_i)``. After a step each point goes back to the
    plane of its face; every ``exact_every`` steps and at the end of a level it is projected
    exactly onto the surface (:func:`_project`: walking ring by ring from the face it was on,
    so points move across the surface and never jump to another part of it). The new samples
    of a level start their walk where the cheap walk by face centroids
    (:meth:`_Projector.descend`) from the face of their nearer old sample ends. The coarse
    levels remove the bends of the graph path as a whole, the fine ones the zig-zag of its steps.
    """
    proj = projector or _Projector(surface)
    pinned = np.asarray(pinned, dtype=bool)
    pins = np.flatnonzero(pinned)
    stretch = min(_s.row_norms(np.diff(P[a : b + 1], axis=0)).sum() for a, b in zip(pins[:-1], pins[1:]))
    levels, s = [], stretch / 4.0
    while s > spacing:
        levels.append(s)
        s /= 2.0
    levels.append(spacing)
    for level in levels:
        P, faces, pinned = _resample(P, faces, pinned, level)
        free = ~pinned
        if not np.logical_or.reduce(free):
            continue
        P[free], faces[free] = proj.project(P[free], proj.descend(P[free], faces[free]))
        N, C = proj.planes(faces)
        idx = free.nonzero()[0]
        # the steps run on the slice of interior points (views, no gathers) and give the
        # pinned interior points back after each step: the same arithmetic for every free point
        held = pinned[1:-1].nonzero()[0]
        keep = P[1:-1][held].copy()
        inner = P[1:-1]
        hold = len(held) > 0  # (only lines with interior control points hold any)
        for it in range(1, iterations + 1):
            inner += step * (0.5 * (P[:-2] + P[2:]) - inner)
            if hold:
                inner[held] = keep
            if it % exact_every == 0 or it == iterations:
                P[idx], f = proj.project(P[idx], faces[idx])
                if np.logical_or.reduce(f != faces[idx]):
                    faces[idx] = f
                    N, C = proj.planes(faces)
            else:
                Ni = N[1:-1]
                h = inner - C[1:-1]
                h *= Ni
                off = h[:, 0] + h[:, 2]  # (x0 n0 + x2 n2) + x1 n1, the order numpy 1.26's einsum takes
                off += h[:, 1]
                inner -= off[:, None] * Ni
                if hold:
                    inner[held] = keep
    return P, faces, np.flatnonzero(pinned)


def round_controls(surface, P, faces, controls, projections=20, *, projector=None):
    """Make the line C1 through its interior control points (Hermite blend on the surface).

    After shortening, the stretches between control points are near-geodesic and meet at a
    corner at each interior control point. Each stretch (arc-length fraction ``s``, length
    ``L``) is offset by ``L * (H1(s) (t0 - g0) + H2(s) (t1 - g1))`` with the Hermite tangent
    bases ``H1 = s (1 - s)^2``, ``H2 = -s^2 (1 - s)``, ``g`` its own end tangents and ``t`` the
    mean of the incoming and outgoing tangents at an interior control point (its own tangent
    at the two ends of the line), then put back on the surface. Control points stay put.
    """
    if len(controls) <= 2:
        return P, faces
    P = P.copy()
    unit = lambda v: v / max(np.linalg.norm(v), 1e-300)  # noqa: E731
    start = [unit(P[c + 1] - P[c]) for c in controls[:-1]]
    end = [unit(P[c] - P[c - 1]) for c in controls[1:]]
    want = [start[0]] + [unit(end[j] + start[j + 1]) for j in range(len(controls) - 2)] + [end[-1]]
    moved = np.zeros(len(P), bool)
    for j, (a, b) in enumerate(zip(controls[:-1], controls[1:])):
        seg = P[a : b + 1]
        cum = np.concatenate([[0.0], np.cumsum(_s.row_norms(np.diff(seg, axis=0)))])
        L = cum[-1]
        sp = cum[1:-1] / L
        h1, h2 = sp * (1 - sp) ** 2, -(sp**2) * (1 - sp)
        P[a + 1 : b] += L * (h1[:, None] * (want[j] - start[j]) + h2[:, None] * (want[j + 1] - end[j]))
        moved[a + 1 : b] = True
    P[moved], faces[moved] = _project(surface, P[moved], faces[moved], walks=projections, projector=projector)
    return P, faces


def _chord_faces(surface, Q):
    """A face at the vertex nearest to each point of the straight chords between consecutive
    control points ``Q``, sampled about an edge length apart: where a shortened line tends to
    go (used only to fill the projector's tables ahead)."""
    pts = []
    for a, b in zip(Q[:-1], Q[1:]):
        n = int(np.linalg.norm(b - a) / surface.edge_length) + 2
        pts.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    _, near = surface.tree.query(np.concatenate(pts))
    return surface.vf_faces.take(surface.vf_indptr.take(near))


def wrinkle_path(
    surface, points=None, vertices=None, *, tolerance=None, spacing=None, iterations=12, name="wrinkle"
):
    """The smoothed surface line of one wrinkle (see the module notes for every rule).

    Parameters
    ----------
    surface : :class:`~headaging_addon.core.surface.SurfaceMesh`.
    points : (c, 3) float control points in object space, or ``vertices`` : (c,) int.
    tolerance : largest accepted distance of a free point from the surface (object units).
    spacing : sample spacing of the smoothed line (object units); default the median
        step of the graph path.
    Returns a :class:`WrinklePath`.
    """
    Q, qf = snap_controls(surface, points, vertices, tolerance=tolerance, name=name)
    parts, fparts, pins, visited = [Q[:1]], [qf[:1]], [True], 0
    for i in range(len(Q) - 1):
        P, f, seen = graph_path(surface, Q[i], qf[i], Q[i + 1], qf[i + 1], name=name)
        visited += seen
        parts.append(P[1:])
        fparts.append(f[1:])
        pins += [False] * (len(P) - 2) + [True]
    G = np.concatenate(parts)
    Gf = np.concatenate(fparts)
    pinned = np.array(pins)
    if spacing is None:
        # the graph path repeats a point where a control point sits on a vertex: ignore
        # those zero steps, or the median (and the number of smoothing samples) collapses
        steps = _s.row_norms(np.diff(G, axis=0))
        steps = steps[steps > 1e-6 * surface.edge_length]
        spacing = _median(steps) if len(steps) else surface.edge_length
    spacing = max(float(spacing), 0.05 * surface.edge_length)
    proj = _Projector(surface)
    proj.prime(np.concatenate([Gf, _chord_faces(surface, Q)]))
    P, faces, controls = smooth_on_surface(surface, G.copy(), Gf, pinned, spacing, iterations, projector=proj)
    P, faces = round_controls(surface, P, faces, controls, projector=proj)
    return WrinklePath(
        points=P, faces=faces, controls=controls, graph_points=G, visited=visited, projector=proj
    )
