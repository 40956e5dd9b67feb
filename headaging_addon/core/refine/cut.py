"""Line-aligned refinement: cut a mesh region along level lines of scalar fields (``method="aligned"``).

Where :mod:`.bisect` halves edges until they are short enough everywhere, this cuts the faces
only along the curves that matter: the level lines ``phi = c`` of a field ``phi`` (for a wrinkle,
the signed distance across its line; the levels are the rows its profile needs, the line itself
at 0). Every row then is a chain of mesh edges; along a row the edges are as long as the base
mesh's faces are wide, across the rows as short as the rows are apart (anisotropic).

Rule, for each :class:`CutField` in turn (``faces``: the base faces it may cut; ``phi``: a callable
giving (k,) values at (k, 3) positions; ``levels``: sorted; ``snap``: per level, a tolerance;
``constrain``: its lines must stay edges; ``slide``: how far its vertices may later move):

1. Its faces join the working set as their initial triangles (quads cut along the shorter
   diagonal, :func:`.faces.initial_triangles`); the working set holds convex polygons, each
   inside one initial triangle (:mod:`.cutpoly`). The new vertices earlier fields left on the
   sides of these polygons (from faces next to theirs) are put into them first
   (:func:`.cutfix.insert_hanging`).
2. ``phi`` is evaluated at the polygons' corners. A base face with a polygon side across which
   ``phi`` changes by more than ``lipschitz`` times the side's length (a jump of the field, where
   every level in between would cross that side, crowded together) is left out of this field:
   the field's crossings on its base edges hang there, as on the faces beyond the field's. A
   corner an earlier non-constraining field made, close to a level of a constraining one, slides
   along its edge onto it, never past another corner there (:mod:`.cutslide`); a corner within ``snap[i]`` of level ``i``, or within ``EDGE_SNAP`` of its
   longest polygon side (in units of ``phi``, a distance), is taken to be on it (the line passes through it
   instead of a hair beside it, which would leave a sliver).
3. Each polygon whose values span some levels is cut into the slabs between them
   (:func:`.cutpoly.cut_polygons`). A crossing of side ``lo-hi`` (vertex ids, lo < hi) at a
   level is one new vertex, made once per side and level, so both polygons of a side share it
   (conforming, no T-junction). For a constraining field it sits where ``phi`` reaches the level
   (solved by the field where it offers a ``roots`` method, exactly for the row field, else by regula
   falsi on the side, ``ROOT_STEPS`` steps; sides across a jump of ``phi`` and sides whose roots
   would leave the levels' order keep the linear guesses), else at the linear guess.

Then every polygon is fanned from the corner that gives the largest smallest angle (where every
fan has a flat triangle, corners in line on two of its sides, the triangulation of
:func:`.cutpoly.best_fans` without one; a flat triangle later cut would cross its one straight
side twice at one level, and leave a triangle with a repeated corner); faces no
field cut but with new vertices on their sides (the *transition*, one ring of faces) are
triangulated with them (dynamic programming for the largest smallest angle, no triangle with its
three corners on one side: :func:`.cutfix.repair_hanging`); and edges inside one initial triangle
flip where that raises the smallest angle, never along a constraining line (:mod:`.cutflip`).

Every new vertex lies on a base edge (its weights: ``1 - s`` and ``s`` of the two ends) or inside
one base face (weights over its corners): the plan keeps the representation of
:class:`.plan.RefinementPlan` exactly (``smooth=True`` would place the vertices on the smooth
edge curves and patches of :mod:`.smooth`, which moves them a little off the level lines; the
wrinkle planner then evaluates its erosion at the flat positions, ``with_flat``, where the level
values hold exactly). Everything is deterministic (stable sorts, keys of vertex ids and level
numbers, no hash order). Units are those of the positions; ``phi`` in the same units as ``snap``.

Angles: no bound of the Rosenberg-Stenger kind holds here: base vertices stay where they are, so
a line passing at distance ``e`` beside a vertex whose next vertex beyond the line is ``h`` away
makes an angle of about ``e / h`` radians (``e >= snap`` after snapping). The stated limit is
measured (README, tests/core/test_refine_aligned.py); ``stats["min_angle_after_deg"]`` reports
what was made and ``min_angle_deg`` refuses less.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import arrays
from ..errors import HeadagingError, MeshError
from . import cutpoly
from .cutfix import assemble_cut, insert_hanging, repair_hanging
from .cutflip import improve_angles
from .cutslide import slide_onto
from .cutvert import carriers, key_order
from .faces import corner_angles, initial_triangles
from .tables import Columns, Neighbourhood, lengths

ROOT_STEPS = 6
#: a corner closer to a level of a constraining field than this fraction of its longest polygon
#: side is taken onto the level (the thin-triangle limit, README; at most 0.45 of the levels' gap)
EDGE_SNAP = 0.1
ROOT_TOLERANCE = 1e-3  # of the change of phi along the side: a crossing found closer is a root


@dataclass
class CutField:
    """One field to cut along: ``faces`` (sorted base face ids), ``phi(X (k, 3)) -> (k,)``, ``levels``
    (m,) sorted distinct values of ``phi``, ``snap`` (m,) tolerances (same units)."""

    faces: np.ndarray
    phi: object
    levels: np.ndarray
    snap: np.ndarray
    constrain: bool = True  # its level lines stay edges when triangles are flipped (:mod:`.cutflip`)
    slide: float = 0.0  # how far its vertices may later slide onto a constraining field's lines
    #: a face with a piece of a side across which ``phi`` changes by more than this times its length
    #: (a jump) is not cut: its levels would all cross there, crowded together (None: cut all)
    lipschitz: float | None = None


class CutWork:
    """The working triangles and new vertices of a cut refinement (global vertex ids).

    Triangles: ``tv`` (t, 3) ids, ``tsrc`` (t,) base face, ``tcw`` (t, 3, 4) each corner's weights over
    the corners of that face, ``alive``. New vertex ``j`` (id ``n + j``): ``pos`` (flat), ``par`` (the
    two ends of the edge it was cut on) and ``u``, ``carrier`` (base edge (a, b), a < b, it lies on,
    or -1) with ``cs`` its parameter from ``a``, ``face``/``fcw`` (a face holding it and its weights
    there), ``batch`` (the field that made it).
    """

    def __init__(self, V, fv, fs, nbh):
        self.V, self.fv, self.fs, self.n, self.nbh = V, fv, fs, len(V), nbh
        i64 = np.int64
        self.tv, self.tsrc = np.zeros((0, 3), i64), np.zeros(0, i64)
        self.tcw, self.alive = np.zeros((0, 3, 4)), np.zeros(0, bool)
        self.tmin = np.zeros(0)  # each triangle's smallest angle (radians) where known, else nan
        self.tinit = np.zeros(0, i64)  # the initial triangle each one lies in (-1: a transition face)
        W = 3  # storage width: widened to the widest polygon so far (at most cutpoly.K corners)
        self.polys = Columns(
            pv=((W,), i64),
            pn=((), i64),
            psrc=((), i64),
            pcw=((W, 4), float),
            pinit=((), i64),
            palive=((), bool),
        )
        self.root_tolerance = ROOT_TOLERANCE
        self.labels = {}  # vertex id -> the (field, level) lines of constraining fields it lies on
        self.on_line = np.zeros(self.n, bool)  # per vertex id: whether it has labels
        self.pos, self.par, self.u = np.zeros((0, 3)), np.zeros((0, 2), i64), np.zeros(0)
        self.carrier, self.cs = np.zeros((0, 2), i64), np.zeros(0)
        self.face, self.fcw = np.zeros(0, i64), np.zeros((0, 4))
        self.fcw_lo, self.fcw_hi, self.slide = np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0)
        self.cs_lo, self.cs_hi = np.zeros(0), np.zeros(0)
        self.faces, self.init_min_angle = np.zeros(0, i64), np.zeros(0)
        self.changed = np.zeros(0, i64)  # base faces whose triangles were cut or repaired
        self.ring, self._init_faces, self._batch = np.zeros(0, i64), np.zeros(0, i64), 0
        self.snapped = {}  # field number -> (ids, levels): corners taken onto a level they were beside
        self._n_init, self._constrain, self._slide = 0, False, 0.0

    def X(self, ids):
        """Flat positions (k, 3) of vertices ``ids``."""
        out = arrays.rows(self.V, np.minimum(ids, self.n - 1))
        new = ids >= self.n
        if new.any():
            out[new] = arrays.rows(self.pos, ids[new] - self.n)
        return out

    def activate(self, faces):
        """Add the initial triangles of the base ``faces`` not yet in the working set."""
        faces = arrays.not_in_sorted(faces, self.faces)
        if not len(faces):
            return
        tri, src, place, ntri, first, _quad, Pt = initial_triangles(self.V, self.fv, self.fs, faces)
        cw = np.zeros((len(tri), 3, 4))
        np.put_along_axis(cw, place[:, :, None], 1.0, axis=2)
        pv, pn, pcw = cutpoly.as_polygons(tri, cw)
        self.append_polygons(pv, pn, src, pcw, np.arange(len(tri)) + self._n_init)
        self._n_init += len(tri)
        self.faces = arrays.merge_sorted(self.faces, faces)
        smallest = np.degrees(np.minimum.reduceat(corner_angles(Pt).min(axis=1), first))
        self.init_min_angle = np.concatenate([self.init_min_angle, smallest])
        self._init_faces = np.concatenate([self._init_faces, faces])
        self.nbh.cover(arrays.sorted_unique(tri.reshape(-1)))

    def _append_tris(self, tv, src, cw, tinit, angles=None):
        """Append triangles ``tv`` (t, 3) of base faces ``src``, corner weights ``cw`` (t, 3, 4), initial
        triangles ``tinit``; ``angles`` (t,): their smallest angles where known (nan: not yet)."""
        self.tmin = np.concatenate([self.tmin, np.full(len(tv), np.nan) if angles is None else angles])
        self.tinit = np.concatenate([self.tinit, tinit])
        self.tv = np.concatenate([self.tv, tv])
        self.tsrc = np.concatenate([self.tsrc, src])
        self.tcw = np.concatenate([self.tcw, cw])
        self.alive = np.concatenate([self.alive, np.ones(len(tv), bool)])

    def cut(self, field, max_new):
        """Cut the working polygons of ``field.faces`` along its levels (steps 1-3 of the module notes)."""
        faces = np.asarray(field.faces, np.int64)
        self.activate(faces)
        self._phi = field.phi
        levels = np.asarray(field.levels, np.float64)
        p = np.flatnonzero(self.palive & arrays.in_sorted(self.psrc, faces))
        if not len(p) or not len(levels):
            return
        p = insert_hanging(self, p)
        valid = np.arange(self.pv.shape[1])[None, :] < self.pn[p][:, None]
        ids, inv = arrays.unique_inverse(self.pv[p][valid])
        X = self.X(ids)
        at = getattr(field.phi, "vertices", None)  # (a field may know its values at mesh vertices)
        phi = np.asarray(field.phi(X) if at is None else at(self.V, ids, X, self.n), np.float64)
        if field.lipschitz is not None:
            p, valid, ids, inv, phi, X = _without_jumps(self, field.lipschitz, p, valid, ids, inv, phi, X)
            if not len(p):
                return
        if field.constrain and len(levels) > 1:
            gaps = np.diff(levels)
            slid = slide_onto(self, ids, phi, levels, np.minimum(np.r_[gaps, np.inf], np.r_[np.inf, gaps]))
            moved = np.flatnonzero(slid != phi)  # (these vertices moved onto a level)
            phi, X[moved] = slid, self.X(ids[moved])
        before = phi
        phi = _snap(phi, levels, np.asarray(field.snap), EDGE_SNAP * _longest_sides(self, p, valid, inv, X))
        if field.constrain:
            moved = np.flatnonzero(phi != before)
            self.snapped[self._batch] = (ids[moved], phi[moved])
        self._constrain, self._slide = field.constrain, field.slide
        if field.constrain:  # vertices on a level line (snapped onto it or exactly there)
            on = np.minimum(np.searchsorted(levels, phi), len(levels) - 1)
            for v, k in zip(ids[levels[on] == phi].tolist(), on[levels[on] == phi].tolist()):
                self.labels[v] = self.labels.get(v, ()) + ((self._batch, k),)
            self._mark_on_line(ids[levels[on] == phi])
        ph = np.full(valid.shape, np.nan)
        ph[valid] = phi[inv]
        cutpoly.cut_polygons(self, field, levels, p, ph)
        if len(self.pos) > max_new:
            raise HeadagingError(f"refinement needs more than {max_new} new vertices")

    # the working polygons (views of the growable columns, :class:`.tables.Columns`)
    pv = property(lambda self: self.polys.view("pv"))
    pn = property(lambda self: self.polys.view("pn"))
    psrc = property(lambda self: self.polys.view("psrc"))
    pcw = property(lambda self: self.polys.view("pcw"))
    pinit = property(lambda self: self.polys.view("pinit"))
    palive = property(lambda self: self.polys.view("palive"))

    def append_polygons(self, pv, pn, src, pcw, pinit):
        """Append polygons ``pv`` (m, w >= max(pn)) with weights ``pcw`` (m, w, 4); the storage is as
        wide as the widest polygon so far (-1 and zero weights past each one's corners)."""
        w, have = int(pn.max(initial=3)), self.polys.pv.shape[1]
        pv, pcw = pv[:, :w], pcw[:, :w]
        if w > have:
            self.polys.widen("pv", w, -1)
            self.polys.widen("pcw", w, 0.0)
            have = w
        if pv.shape[1] < have:
            pad = have - pv.shape[1]
            pv = np.concatenate([pv, np.full((len(pn), pad), -1, np.int64)], axis=1)
            pcw = np.concatenate([pcw, np.zeros((len(pn), pad, 4))], axis=1)
        self.polys.append(pv=pv, pn=pn, psrc=src, pcw=pcw, pinit=pinit, palive=np.ones(len(pn), bool))

    def triangulate(self):
        """The alive polygons as triangles (the working triangles of the later steps)."""
        p = np.flatnonzero(self.palive)
        tv, tcw, owner, angles = cutpoly.best_fans(self.X, self.pv[p], self.pn[p], self.pcw[p], angles=True)
        self._append_tris(tv, self.psrc[p][owner], tcw, self.pinit[p][owner], angles)

    def _root(self, lo, hi, c, plo, phi_):
        """Where ``phi`` reaches ``c`` on the segments lo-hi: ``(u, err)``, (k,) fractions from lo and
        ``|phi - c|`` there (the ends' values bracket the level). A field with a ``roots`` method
        solves its own (the row field: exactly, :mod:`..wrinkles.rowroots`); the crossings it does
        not find, and those of other fields, by Illinois regula falsi from the linear guess
        (``ROOT_STEPS`` steps)."""
        A = self.X(lo)
        D = self.X(hi) - A
        fa, fb = plo - c, phi_ - c
        roots = getattr(self._phi, "roots", None)
        if roots is None:
            return regula_falsi(self._phi, A, D, c, fa, fb)
        u, f, found = roots(A, D, c, -fa / (fb - fa))
        rest = np.flatnonzero(~found)
        if len(rest):
            u[rest], f[rest] = regula_falsi(self._phi, A[rest], D[rest], c[rest], fa[rest], fb[rest])
        return u, np.abs(f)

    def new_vertices(self, lo, hi, level, u_of, src, cwlo, cwhi):
        """Ids and fractions of the crossings (side lo-hi, level; every key of one pass at once): one
        new vertex per key, in key order; ``u_of(first)`` gives the fractions of the first rows of the
        keys (sorted by key)."""
        order, first = key_order(lo, hi, level, self.n + len(self.pos))
        group = np.cumsum(first) - 1
        rep = order[first]
        base = self.n + len(self.pos)
        labels = self.labels
        own = {}  # a constraining field's crossing lies on its level line
        if self._constrain:
            ks = level[rep].tolist()
            line = {k: ((self._batch, k),) for k in set(ks)}  # one tuple per level, shared
            own = dict(zip(range(base, base + len(rep)), map(line.__getitem__, ks)))
        self._mark_on_line()  # (grown to cover every vertex so far)
        both = np.flatnonzero(self.on_line[lo[rep]] & self.on_line[hi[rep]])
        for g, x, y in zip(both.tolist(), lo[rep[both]].tolist(), hi[rep[both]].tolist()):
            ly = labels[y]  # on a line through both ends: on it too
            lab = tuple(z for z in labels[x] if z in ly)
            if lab:
                own[base + g] = lab + own.get(base + g, ())
        labels.update(own)
        self._mark_on_line(np.fromiter(own, np.int64, len(own)))
        u = u_of(rep)
        self._add_vertices(rep, lo, hi, u, src, cwlo, cwhi)
        out, u_row = np.empty(len(lo), np.int64), np.empty(len(lo))
        out[order], u_row[order] = base + group, u[group]
        return out, u_row

    def _mark_on_line(self, ids=None):
        """Note that the vertices ``ids`` (default none) have labels (:attr:`on_line`, grown to cover
        every vertex)."""
        ids = np.zeros(0, np.int64) if ids is None else ids
        size = max(self.n + len(self.pos), int(ids.max(initial=-1)) + 1)
        if size > len(self.on_line):
            grow = max(size - len(self.on_line), len(self.on_line) // 4)
            self.on_line = np.concatenate([self.on_line, np.zeros(grow, bool)])
        self.on_line[ids] = True

    def _add_vertices(self, r, lo, hi, u, src, cwlo, cwhi):
        lo, hi, src = lo[r], hi[r], src[r]
        X = (1.0 - u)[:, None] * self.X(lo) + u[:, None] * self.X(hi)
        carrier, cs, s_lo, s_hi = carriers(self, lo, hi, u, src, cwlo[r], cwhi[r])
        self.cs_lo, self.cs_hi = np.concatenate([self.cs_lo, s_lo]), np.concatenate([self.cs_hi, s_hi])
        self.fcw_lo, self.fcw_hi = (
            np.concatenate([self.fcw_lo, cwlo[r]]),
            np.concatenate([self.fcw_hi, cwhi[r]]),
        )
        self.slide = np.concatenate([self.slide, np.full(len(r), float(self._slide))])
        self.pos = np.concatenate([self.pos, X])
        self.par = np.concatenate([self.par, np.stack([lo, hi], axis=1)])
        self.u = np.concatenate([self.u, u])
        self.carrier = np.concatenate([self.carrier, carrier])
        self.cs = np.concatenate([self.cs, cs])
        self.face = np.concatenate([self.face, src])
        self.fcw = np.concatenate([self.fcw, (1.0 - u)[:, None] * cwlo[r] + u[:, None] * cwhi[r]])


def regula_falsi(field, A, D, c, fa, fb):
    """Where ``field`` reaches ``c`` (k,) on the segments ``A + u D`` (A, D (k, 3)), the values at
    their ends minus ``c`` being ``fa`` and ``fb`` (opposite signs): ``(u (k,), |field - c|)`` after
    ``ROOT_STEPS`` steps of Illinois regula falsi from the linear guess."""
    follow = getattr(field, "follow", None)  # a field may evaluate moving points faster
    phi = follow() if follow is not None else field
    a, b = np.zeros(len(A)), np.ones(len(A))
    u = a - fa * (b - a) / (fb - fa)
    for _ in range(ROOT_STEPS):
        f = np.asarray(phi(A + u[:, None] * D), np.float64) - c
        left = np.sign(f) == np.sign(fa)
        # replace the end on the root's side; halve the value kept at the other (Illinois)
        a, fa, fb = np.where(left, u, a), np.where(left, f, fa), np.where(left, 0.5 * fb, fb)
        b, fb, fa = np.where(left, b, u), np.where(left, fb, f), np.where(left, fa, 0.5 * fa)
        u = np.clip(a - fa * (b - a) / np.where(fb != fa, fb - fa, 1.0), a, b)
    f = np.asarray(phi(A + u[:, None] * D), np.float64) - c
    return u, np.abs(f)


def _without_jumps(work, bound, p, valid, ids, inv, phi, X):
    """The polygons ``p`` (their corner mask ``valid``, distinct corners ``ids`` (sorted) at ``X``,
    ``inv``, values ``phi``) less those of every base face with a polygon side across which ``phi``
    changes by more than ``bound`` times its length (a jump, :attr:`CutField.lipschitz`); returns
    ``(p, valid, ids, inv, phi, X)`` of the rest."""
    corner = np.zeros(valid.shape, np.int64)
    corner[valid] = inv
    after = corner[np.arange(len(p))[:, None], cutpoly._next(work.pn[p], valid.shape[1])][valid]
    here = corner[valid]
    jump = np.abs(phi[here] - phi[after]) > bound * lengths(X[here], X[after])
    if not jump.any():
        return p, valid, ids, inv, phi, X
    bad = arrays.sorted_unique(work.psrc[p][np.nonzero(valid)[0][jump]])
    keep = ~arrays.in_sorted(work.psrc[p], bad)
    p, valid = p[keep], valid[keep]
    kept, inv = arrays.unique_inverse(work.pv[p][valid])
    at = np.searchsorted(ids, kept)
    return p, valid, kept, inv, phi[at], X[at]


def _longest_sides(work, p, valid, inv, X):
    """(len(X),) the longest side of the polygons ``p`` at each of their distinct corners (positions
    ``X``; ``inv`` maps the polygons' corners, ``valid`` (m, w) row by row, to them)."""
    corner = np.zeros(valid.shape, np.int64)
    corner[valid] = inv
    after = np.take_along_axis(corner, cutpoly._next(work.pn[p], valid.shape[1]), axis=1)[valid]
    length = lengths(np.take(X, inv, axis=0), np.take(X, after, axis=0))
    h = np.zeros(len(X))
    np.maximum.at(h, inv, length)
    np.maximum.at(h, after, length)
    return h


def _snap(phi, levels, snap, extra=None):
    """``phi`` with every value within ``snap[i]`` of level ``i`` set to that level; ``extra`` (k,):
    per value, a larger tolerance (capped at 0.45 of the gaps to the neighbouring levels)."""
    at = (
        np.clip(np.searchsorted(levels, phi), 1, len(levels) - 1)
        if len(levels) > 1
        else np.zeros(len(phi), int)
    )
    cand = np.stack([at - 1, at], axis=1) if len(levels) > 1 else at[:, None]
    gap = np.abs(phi[:, None] - levels[cand])
    best = np.take_along_axis(cand, np.argmin(gap, axis=1)[:, None], axis=1)[:, 0]
    tol = snap[best]
    if extra is not None:
        gaps = np.diff(levels)
        room = 0.45 * np.minimum(np.r_[np.inf, gaps], np.r_[gaps, np.inf])
        tol = np.maximum(tol, np.minimum(extra, room[best]))
    close = np.abs(phi - levels[best]) <= tol
    return np.where(close, levels[best], phi)


def plan_cut_refinement(
    V,
    face_verts,
    face_starts,
    fields,
    *,
    topology=None,
    smooth=False,
    min_angle_deg=None,
    max_new_verts=2_000_000,
    with_flat=False,
):
    """A :class:`.plan.RefinementPlan` that cuts the faces of every :class:`CutField` along its levels.

    V (n, 3), faces as in :mod:`..mesh`; ``fields`` a list of :class:`CutField` (applied in order);
    ``topology`` the mesh's :class:`.topology.RefineTopology` (else built from the faces);
    ``smooth``: new vertices on the smooth edge curves and patches of :mod:`.smooth`;
    ``min_angle_deg``: raise :class:`MeshError` if an added triangle has a smaller angle.
    An empty plan when no level crosses a face. ``with_flat``: return ``(plan, W_flat, snapped)``,
    W_flat (p, n) CSR the flat weights of the new vertices (on the level lines, where ``phi`` is
    evaluated), whatever the placement, and ``snapped`` {field number: (ids, levels)}, the
    vertices a constraining field took onto a level they lay beside (step 2).
    """
    from .cutgrade import cut_to_rows, rim_into_pieces
    from .plan import RefinementPlan, _check_mesh, empty_plan
    from .topology import topology_fingerprint

    V = np.asarray(V, dtype=np.float64)
    face_verts = np.asarray(face_verts, dtype=np.int64)
    face_starts = np.asarray(face_starts, dtype=np.int64)
    _check_mesh(V, face_verts, face_starts, topology)
    n = len(V)
    nbh = Neighbourhood(
        n,
        face_verts,
        face_starts,
        *(() if topology is None else (topology.vc_indptr, topology.vc_corners, topology.vc_faces)),
    )
    work = CutWork(V, face_verts, face_starts, nbh)
    for b in range(len(fields)):
        cut_to_rows(work, fields, b, max_new_verts)
    if not len(work.pos):
        plan = empty_plan(V, face_verts, face_starts, topology=topology)
        return (plan, plan.vert_weights, work.snapped) if with_flat else plan
    rim_into_pieces(work)  # (the polygons triangulated knowing all their points)
    repair_hanging(work)
    improve_angles(work)
    fp = topology.fingerprint if topology is not None else topology_fingerprint(face_verts, face_starts)
    plan, W_flat = assemble_cut(work, n, face_verts, face_starts, fp, smooth, RefinementPlan)
    worst = plan.stats["min_angle_after_deg"]
    if min_angle_deg is not None and worst < min_angle_deg:
        raise MeshError(
            f"refining would create a {worst:.2f} degree angle in face {plan.stats['worst_face']}, "
            f"below min_angle_deg={min_angle_deg}"
        )
    return (plan, W_flat, work.snapped) if with_flat else plan
