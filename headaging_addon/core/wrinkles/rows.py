"""The rows a wrinkle's profile needs, and the field the line-aligned refinement cuts along.

The aligned refinement (:mod:`..refine.cut`) puts chains of edges into the mesh along curves at
fixed signed distances ``t * width`` from the wrinkle line (its *rows*): the line itself (``t = 0``,
where the erosion is 0: the groove bottom lies on mesh edges all along the line), the crest on
each side, and as few others as the profile's shape asks for. Between two rows the mesh shows the
profile linearly interpolated, so the rows are chosen on the profile alone (:func:`profile_rows`):
from the line outwards, each next row is the farthest one with the straight line between the two
within ``ROW_TOLERANCE / resolution^2`` (fraction of the depth) of the profile, with rows at the
crest and at the band's edge (``t = 1``) always. Beyond the crest the rows are also there for
the shading: smooth shading interpolates vertex normals across each strip between two rows, so
one more row mirrors the one before the crest (the crest's normal then averages two equal strips)
and no strip further out is wider than ``MAX_ROW_GAP`` (tests/core/test_crease_shading.py: the
outer slope's shading error, p95, 17.2 degrees with the one strip from the crest to 0.8675, 5.6
with these rows, bisection 8.3). For the default crease (groove 0.3) that is the line, 0.055,
0.22, the crest at 0.28, 0.34, 0.515, 0.6925, 0.8675 and 1 on each side: 17 rows.

The field is the signed distance across the line (object units, > 0 on the left as seen from
outside looking along the line): the straight distance to the polyline, beyond its ends the
distance to its end tangent lines (so the rows run on straight past the ends instead of curving
around them), with the side told by the normal of the face each line sample lies on.

A vertex within ``snap`` of a row is taken as on it (it would otherwise leave a sliver beside it):
``SNAP_CRITICAL * width`` for the line and the crest rows (0.03: the groove bottom then lies at most
f(0.03) = 3 % of the depth above the line, the crest as much below its height), a quarter of the gap
to the next row for the others.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .. import mesh as _mesh
from .. import surface as _s
from ..arrays import dot_rows, ranges, unique_inverse
from ..refine.cut import CutField, plan_cut_refinement
from . import erosion as _e
from . import path as _path
from .projector import _project
from .rowroots import line_roots

ROW_TOLERANCE = 0.04
SNAP_CRITICAL = 0.03
SNAP_GAP = 0.25
LINE_SAMPLES = 4.0
TAPER_STEP = 0.2
ALONG_ASPECT = 6.0
#: beyond the crest no strip between two rows is wider than this (widths): smooth shading
#: interpolates vertex normals across a strip, so a wide one shades the slope wrong
#: (tests/core/test_crease_shading.py)
MAX_ROW_GAP = 0.2
SNAP_ALONG = 0.3


@lru_cache(maxsize=64)
def profile_rows(profile="crease", groove=0.3, carve=0.0, resolution=1.0):
    """``(t (r,), snap (r,), critical (r,) bool)``: the rows 0 < t <= 1 of one side (the line, t = 0,
    is added by the caller), their snap tolerances in units of the width, and which are crests."""
    tol = ROW_TOLERANCE / max(resolution, 1e-6) ** 2
    t = np.linspace(0.0, 1.0, 401)
    f = _e.profile(t, profile, groove, carve)
    crest = int(np.argmax(f))
    rows = [0]
    for end in (crest, len(t) - 1):
        a = rows[-1]
        count = len(_greedy(t, f, a, end, tol))
        lo, hi = 0.0, tol  # the smallest tolerance giving as few rows: the rows evenly loaded
        for _ in range(16):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if len(_greedy(t, f, a, end, mid)) <= count else (mid, hi)
        rows += _greedy(t, f, a, end, hi)
    rows = _flank_crest(t, rows, rows.index(crest), MAX_ROW_GAP)
    tr = t[np.asarray(rows)]
    gaps = np.diff(tr)
    near = np.minimum(np.r_[gaps, np.inf], np.r_[np.inf, gaps])  # gap to the nearer neighbour row
    critical = np.zeros(len(tr), bool)
    critical[0] = True
    critical[rows.index(crest)] = True
    snap = np.where(critical, np.minimum(SNAP_CRITICAL, SNAP_GAP * near), SNAP_GAP * near)
    return tr[1:], snap[1:], critical[1:], float(snap[0])


def _flank_crest(t, rows, c, gap):
    """``rows`` (sample indices into ``t``, the crest at place ``c``) with a row beyond the crest as
    far from it as the row before it (so the crest's vertex normal sees two equal strips, a central
    difference), and every gap beyond that row wider than ``gap`` split evenly."""
    mirror = 2 * rows[c] - rows[c - 1]
    out = rows[: c + 1] + ([mirror] if mirror < rows[c + 1] else [])
    for b in rows[c + 1 :]:
        a = out[-1]
        k = int(np.ceil((t[b] - t[a]) / gap - 1e-9))
        out += [int(round(a + (b - a) * j / k)) for j in range(1, k)] + [b]
    return out


def _greedy(t, f, a, end, tol):
    """Rows from sample ``a`` to ``end``: each the farthest whose chord from the previous one stays
    within ``tol`` of ``f`` (sample indices, ``end`` last)."""
    out = []
    while a < end:
        b = np.arange(a + 1, end + 1)
        x = t[a : end + 1]
        # the chord from a to every b, at every sample x (rows) up to b (columns)
        slope = (f[b] - f[a]) / (t[b] - t[a])
        err = np.abs(f[a : end + 1, None] - (f[a] + slope[None, :] * (x[:, None] - t[a])))
        err[x[:, None] > t[b][None, :]] = 0.0
        ok = np.flatnonzero(err.max(axis=0) <= tol)
        a = int(b[ok[-1]]) if len(ok) else a + 1
        out.append(a)
    return out


def line_spacing(surface, spec):
    """Sample spacing of the line for the aligned refinement: ``LINE_SAMPLES`` samples per width, at
    most the mesh's median edge. Between samples the polyline is a chord below a curved surface (by
    ``spacing^2 / (8 R)``); the rows and the groove bottom are measured from it."""
    return min(spec.width / LINE_SAMPLES, surface.edge_length)


def densify(surface, path, spacing):
    """The line ``path`` (a :class:`.path.WrinklePath`) with samples added between its own, at most
    ``spacing`` apart, each projected onto the surface (its samples kept: the same line, closer to
    the surface between them)."""
    P, F = path.points, path.faces
    steps = np.linalg.norm(np.diff(P, axis=0), axis=1)
    k = np.maximum(np.ceil(steps / spacing).astype(np.int64), 1)
    seg = np.repeat(np.arange(len(steps)), k)
    frac = (np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k, k)
    X = P[seg] + frac[:, None] * (P[seg + 1] - P[seg])
    faces = np.where(frac < 0.5, F[seg], F[seg + 1])
    inner = frac > 0
    X[inner], faces[inner] = _project(surface, X[inner], faces[inner], projector=path.projector)
    controls = np.concatenate([np.cumsum(k) - k, [int(k.sum())]])[path.controls]
    return _path.WrinklePath(
        points=np.concatenate([X, P[-1:]]),
        faces=np.concatenate([faces, F[-1:]]).astype(np.int64),
        controls=controls,
        graph_points=path.graph_points,
        visited=path.visited,
        projector=path.projector,
    )


def planned_path(surface, spec, method="aligned"):
    """The line :func:`.plan.plan_wrinkle_aging` uses for ``spec``: :func:`.path.wrinkle_path` (with
    the tolerance the plan gives), densified for the aligned method (:func:`densify`)."""
    path = _path.wrinkle_path(
        surface,
        spec.points,
        spec.vertices,
        tolerance=max(spec.width, 2.0 * surface.edge_length),
        name=spec.name,
    )
    return densify(surface, path, line_spacing(surface, spec)) if method == "aligned" else path


class LineField:
    """Signed distance across a wrinkle line (see the module notes): ``field(X (k, 3)) -> (k,)``."""

    def __init__(self, surface, line, path_faces):
        self.line = line
        faces = np.asarray(path_faces, dtype=np.int64)
        uniq, inv = np.unique(faces, return_inverse=True)
        owner, corner, _ = _s.face_corner_ids(surface, uniq)
        fv = surface.face_verts[corner]
        fs = np.r_[0, np.cumsum(np.bincount(owner, minlength=len(uniq)))]
        N = _mesh.face_normals(surface.V, fv, fs)
        self.seg_normal = N[inv][: len(line.seglen)]  # each segment: the normal at its first sample
        self._last = (np.zeros((0, 3)), np.zeros(0))

    def __call__(self, X):
        """The field at ``X`` (k, 3); the values of the last call are kept, and a call with the same
        positions again (the band's vertices: once to choose the faces across the line, once to cut
        them) returns a copy of them."""
        last_X, last = self._last
        if X.shape == last_X.shape and np.array_equal(X, last_X):
            return last.copy()
        out = self._values(X)
        self._last = (np.array(X, dtype=np.float64), out.copy())
        return out

    def follow(self):
        """The field for the same rows of points called again after small moves (the root search
        of :class:`..refine.cut.CutWork`): the same values, with the line's nearest points tracked
        (:class:`.erosion.NearestTracker`) instead of searched for on every call."""
        track = self.line.tracker()
        return lambda X: self._values(X, track(X))

    def roots(self, A, D, c, u):
        """Where the field reaches ``c`` (k,) on the segments ``A + u D`` (A, D (k, 3)), from the
        fractions ``u`` (k,): ``(u, f, found)``, solved exactly on the line's pieces
        (:func:`.rowroots.line_roots`)."""
        return line_roots(self, A, D, c, u)

    def _values(self, X, near=None):
        return self.evaluate(X, near)[0]

    def vertices(self, V, ids, X, n):
        """The field at the points ``X`` (k, 3) of vertices ``ids`` (k,) (sorted), those below ``n`` the
        mesh's own at ``V[ids]``: their closest points on the line are looked up
        (:meth:`.erosion.Polyline.closest_of`), the same values as a call with ``X``."""
        return self._from_closest(X, *_closest_at(self.line, V, ids, X, n))[0]

    def evaluate(self, X, near=None):
        """``(values (k,), parts)``: the field at ``X`` (k, 3) and the piece of the line it comes
        from there, ``parts = (s, ub, end, seg)`` (:meth:`.erosion.Polyline.nearest`'s segment and
        parameter, whether beyond an end, the segment whose normal tells the side)."""
        s, ub, d2 = self.line.nearest(X, near)
        value, (end, seg) = self._from_closest(X, *self.line.closest_of_segments(s, ub, d2))
        return value, (s, ub, end, seg)

    def _from_closest(self, X, d, foot, arc, tangent):
        """The field at ``X`` from its closest points on the line: ``(values, (end, seg))``."""
        line = self.line
        seg = np.clip(np.searchsorted(line.cum, arc, side="right") - 1, 0, len(line.seglen) - 1)
        N = self.seg_normal[seg]
        off = X - foot
        side = np.einsum("ij,ij->i", np.cross(N, tangent), off)
        end = (arc <= 0.0) | (arc >= line.length)
        if end.any():  # beyond an end: the offset across the end's tangent, within the surface
            lat = np.cross(N[end], tangent[end])
            lat /= np.maximum(np.linalg.norm(lat, axis=1), 1e-300)[:, None]
            d = d.copy()
            d[end] = np.abs(np.einsum("ij,ij->i", lat, off[end]))
        return np.where(side >= 0, d, -d), (end, seg)


def _closest_at(line, V, ids, X, n):
    """:meth:`.erosion.Polyline.closest` of the points ``X`` of vertices ``ids`` (sorted; those below
    ``n`` at ``V[ids]``, looked up with :meth:`~.erosion.Polyline.closest_of`)."""
    k = int(np.searchsorted(ids, n))
    if k == len(ids):
        return line.closest_of(V, ids)
    if k == 0:
        return line.closest(X)
    known, fresh = line.closest_of(V, ids[:k]), line.closest(X[k:])
    return tuple(np.concatenate([a, b]) for a, b in zip(known, fresh))


class ArcField:
    """Arc length along a wrinkle line, continued straight past its ends: ``field(X (k, 3)) -> (k,)``."""

    def __init__(self, line):
        self.line = line
        self.t0, self.t1 = line.end_tangents()

    def __call__(self, X, arc=None):
        """The arc length (k,) at ``X`` (k, 3) (``arc``: that of the closest points, when known)."""
        line = self.line
        arc = line.closest(X)[2] if arc is None else arc
        arc = np.where(arc <= 0.0, dot_rows(X - line.P[0], self.t0), arc)
        return np.where(arc >= line.length, line.length + dot_rows(X - line.P[-1], self.t1), arc)

    def vertices(self, V, ids, X, n):
        """As :meth:`LineField.vertices`: the field at the points ``X`` of vertices ``ids``."""
        return self(X, _closest_at(self.line, V, ids, X, n)[2])


def along_cut_field(spec, line, rows, surface):
    """Cuts across the line, at most ``step`` apart along it from end to end: the smaller of
    ``ALONG_ASPECT`` times the narrowest gap between rows (so the cells between rows are at most that
    many times longer than wide) and ``TAPER_STEP * tau`` (the chord of the taper's smoothstep over
    that step errs by at most ``TAPER_STEP^2 * 6 / 8`` = 3 % of the depth). The faces' corners (their
    arc lengths, merged where closer than half a step) already bring edges across the line; cuts fill
    the gaps between them evenly (a cut close beside a base edge running across the line would leave
    slivers), and two more pass through the line's ends (a vertex where the line ends).
    Only the faces of ``rows`` (the row field) with a corner within the width of the line take them:
    beyond it nothing moves."""
    t, _, _, _ = profile_rows(spec.profile, float(spec.groove), float(spec.carve), float(spec.resolution))
    gap = float(np.diff(np.concatenate([[0.0], t])).min()) * spec.width
    tau = min(max(float(spec.taper), 0.5 * spec.width), 0.5 * line.length)
    step = min(ALONG_ASPECT * gap, TAPER_STEP * tau)
    field = ArcField(line)
    owner, corners = _s.face_corners(surface, rows.faces)
    ids, inv = unique_inverse(corners)  # (each vertex once)
    inside = (np.abs(rows.phi.vertices(surface.V, ids, surface.V[ids], surface.n)) < spec.width)[inv]
    faces = rows.faces[np.bincount(owner, weights=inside, minlength=len(rows.faces)) > 0]
    ids = np.unique(_s.face_corners(surface, faces)[1])
    arcs = np.sort(field.vertices(surface.V, ids, surface.V[ids], surface.n))
    anchors = [0.0]
    for a in arcs[(arcs > 0.5 * step) & (arcs < line.length - 0.5 * step)].tolist():
        if a - anchors[-1] >= 0.5 * step:
            anchors.append(a)
    if line.length - anchors[-1] < 0.5 * step and len(anchors) > 1:
        anchors.pop()
    anchors.append(line.length)
    a = np.asarray(anchors)
    span = a[1:] - a[:-1]
    k = np.maximum(np.ceil(span / step).astype(np.int64), 1)  # cuts per gap between anchors
    j = ranges(np.ones(len(k), np.int64), k - 1).astype(np.float64)  # 1 .. k - 1 in each gap
    inner = np.repeat(a[:-1], k - 1) + np.repeat(span, k - 1) * j / np.repeat(k, k - 1)
    levels = np.concatenate([[0.0], inner, [line.length]])  # between corners only: edges are there
    gaps = np.diff(levels)
    near = np.minimum(np.r_[gaps, np.inf], np.r_[np.inf, gaps])
    return CutField(faces, field, levels, SNAP_ALONG * near, constrain=False, slide=0.25 * float(gaps.min()))


def line_cut_field(surface, spec, line, path_faces, band_verts):
    """The :class:`..refine.cut.CutField` of one wrinkle: the faces around its band beside the line
    (at least one corner not beyond the plane across either end), its rows and snap tolerances."""
    faces = _s.faces_around(surface, band_verts)
    owner, corners = _s.face_corners(surface, faces)
    X = surface.V[corners]
    beyond = line.past_ends(X)
    beside = np.bincount(owner, weights=beyond < 0, minlength=len(faces)) > 0
    t, snap, _, snap0 = profile_rows(
        spec.profile, float(spec.groove), float(spec.carve), float(spec.resolution)
    )
    w = spec.width
    levels = np.concatenate([-t[::-1], [0.0], t]) * w
    tol = np.concatenate([snap[::-1], [snap0], snap]) * w
    return CutField(faces[beside], LineField(surface, line, path_faces), levels, tol)


def cross_sections(V, face_verts, face_starts, erosion, line, width, arcs):
    """The erosion a mesh shows across a wrinkle line, section by section (a measurement).

    For each arc length in ``arcs`` (s,), the plane through that point of ``line`` (a
    :class:`.erosion.Polyline`) across its tangent cuts the faces (``V`` (n, 3) positions,
    ``erosion`` (n,) per vertex, linear on each triangle of a fan); returns ``(bottom (s,),
    crest (s,))``: the lowest erosion within ``0.5 * crest_position * width`` of the line (the groove
    bottom) and the highest within ``width`` (object units, as the erosion).
    """
    fv, fs = np.asarray(face_verts), np.asarray(face_starts)
    sizes = np.diff(fs)
    tris = [fv[fs[:-1][sizes >= 3] + c][:, None] for c in range(3)]
    T = np.concatenate(tris, axis=1)
    for extra in range(4, int(sizes.max(initial=3)) + 1):  # fans of larger faces
        sel = np.flatnonzero(sizes >= extra)
        T = np.concatenate([T, fv[np.stack([fs[sel], fs[sel] + extra - 2, fs[sel] + extra - 1], axis=1)]])
    centre = V[T].mean(axis=1)
    bottom, crest = np.full(len(arcs), np.nan), np.full(len(arcs), np.nan)
    for k, a in enumerate(np.asarray(arcs, dtype=np.float64)):
        s = int(np.clip(np.searchsorted(line.cum, a, side="right") - 1, 0, len(line.seglen) - 1))
        tan = line.seg[s] / line.seglen[s]
        P = line.P[s] + (a - line.cum[s]) * tan
        near = np.flatnonzero(np.linalg.norm(centre - P, axis=1) < 2.0 * width)
        h = (V[T[near]] - P) @ tan  # (t, 3) signed distances to the plane
        pts, vals = [], []
        for i, j in ((0, 1), (1, 2), (2, 0)):
            hi, hj = h[:, i], h[:, j]
            cross = (hi < 0) != (hj < 0)
            u = hi[cross] / (hi[cross] - hj[cross])
            a_, b_ = T[near[cross], i], T[near[cross], j]
            pts.append(V[a_] + u[:, None] * (V[b_] - V[a_]))
            vals.append(erosion[a_] + u * (erosion[b_] - erosion[a_]))
        X, e = np.concatenate(pts), np.concatenate(vals)
        d = np.linalg.norm(X - P, axis=1)
        groove = d <= 0.5 * _e.crest_position() * width
        if groove.any():
            bottom[k] = e[groove].min()
        if (d <= width).any():
            crest[k] = e[d <= width].max()
    return bottom, crest


#: the row field is a signed distance (changes by at most a side's length along it) except where
#: its side flips away from the line or it passes from the distance to the line to the distance to
#: an end's tangent (where the surface bends away under the line, as into the eye socket); the arc
#: length jumps where its closest point does (the concave side of a bend): the faces where a
#: polygon side shows such a jump are not cut by that field (:attr:`..refine.cut.CutField.lipschitz`)
ROW_LIPSCHITZ = 1.5
ALONG_LIPSCHITZ = 4.0


def aligned_plan(surface, lines, smooth, topology):
    """The aligned cut of every wrinkle's band (``lines``: ``(spec, path, line, band verts)``):
    ``(plan, flat, on_row, defect)``. ``flat``: the plan with its new vertices flat (on the rows,
    where the erosion is evaluated); ``on_row`` per wrinkle (vertex ids, row levels) of the vertices
    taken onto a row; ``defect``: "" or what makes the refined faces unusable (see
    :func:`cut_defect`), in which case the caller refines another way."""
    import dataclasses

    fields, group = [], _same_lines(lines)
    for g in range(int(group.max(initial=-1)) + 1):
        members = np.flatnonzero(group == g).tolist()
        s, path, line, verts = lines[max(members, key=lambda i: lines[i][0].width)]
        rows = line_cut_field(surface, s, line, path.faces, verts)
        if len(members) > 1:  # one line at several widths: one field with all their rows
            parts = [line_cut_field(surface, lines[i][0], line, path.faces, verts) for i in members]
            rows.levels, rows.snap = _merged_levels(parts)
        rows.lipschitz = ROW_LIPSCHITZ
        along = along_cut_field(s, line, rows, surface)
        along.lipschitz = ALONG_LIPSCHITZ
        fields += [rows, along]
    plan, W_flat, snapped = plan_cut_refinement(
        surface.V,
        surface.face_verts,
        surface.face_starts,
        fields,
        topology=topology,
        smooth=smooth,
        with_flat=True,
    )
    flat = dataclasses.replace(plan, vert_weights=W_flat)
    none = (np.zeros(0, np.int64), np.zeros(0))
    on_row = [_critical_only(snapped.get(2 * int(group[i]), none), lines[i][0]) for i in range(len(lines))]
    return plan, flat, on_row, cut_defect(plan)


def _critical_only(taken, spec):
    """Of the vertices taken onto rows ``(ids, levels)``, those on the line or a crest: elsewhere
    the erosion at the vertex's own distance is nearer the profile than the row's level."""
    ids, levels = taken
    t, _, critical, _ = profile_rows(
        spec.profile, float(spec.groove), float(spec.carve), float(spec.resolution)
    )
    keep = np.isclose(levels, 0.0) | np.isin(
        np.round(np.abs(levels) / spec.width, 9), np.round(t[critical], 9)
    )
    return ids[keep], levels[keep]


def _same_lines(lines):
    """(w,) group number of each wrinkle: wrinkles whose lines have the same points share one."""
    first = []
    group = np.zeros(len(lines), np.int64)
    for i, (_, _, line, _) in enumerate(lines):
        g = next((k for k, j in enumerate(first) if np.array_equal(lines[j][2].P, line.P)), None)
        if g is None:
            g = len(first)
            first.append(i)
        group[i] = g
    return group


def _merged_levels(fields):
    """Sorted levels and snaps of several row fields of one line; a level closer to a kept one than
    either's snap is dropped (the kept one serves both)."""
    levels = np.concatenate([f.levels for f in fields])
    snap = np.concatenate([f.snap for f in fields])
    order = np.argsort(levels, kind="stable")
    keep_l, keep_s = [], []
    for lv, sn in zip(levels[order].tolist(), snap[order].tolist()):
        if keep_l and lv - keep_l[-1] <= max(sn, keep_s[-1]):
            keep_s[-1] = min(sn, keep_s[-1])
            continue
        keep_l.append(lv)
        keep_s.append(sn)
    return np.asarray(keep_l), np.asarray(keep_s)


def cut_defect(plan):
    """ "" when the plan's added triangles are usable, else a short description: a triangle with a
    repeated corner, or a directed edge used twice (an edge in more than two faces, or faces turned
    against each other). The planner's safety net: the cut made such triangles where the bands of
    different lines overlapped (flat fans of pieces with corners in line, later cut), which it no
    longer does on the presets or on random crossing lines (tests/core/test_refine_overlap.py)."""
    T = plan.face_verts.reshape(-1, 3) if len(plan.face_verts) else np.zeros((0, 3), np.int64)
    repeated = int(np.count_nonzero((T[:, 0] == T[:, 1]) | (T[:, 1] == T[:, 2]) | (T[:, 0] == T[:, 2])))
    a, b = T.reshape(-1), T[:, [1, 2, 0]].reshape(-1)
    keys = a * (int(max(T.max(initial=0), 0)) + 1) + b
    twice = int(len(keys) - len(np.unique(keys)))
    if not repeated and not twice:
        return ""
    return f"{repeated} triangles with a repeated corner, {twice} edges used twice in one direction"
