"""Erosion wrinkles end to end (Skorkovská et al., ICCS 2017): specs in, an aging record out.

:func:`plan_wrinkle_aging` runs, for every enabled :class:`WrinkleSpec`:

1. its line (:mod:`.path`: control points snapped, surface paths, smoothing);
2. its band (:func:`.erosion.band`, reach ``1.1 * width`` + the longest edge of the faces the
   line crosses) and a local check of the faces there (only triangles and quads, no face
   of zero area, no edge shared by more than two faces or twice in one direction);
3. then, for all wrinkles at once, one local, replayable refinement plan. By default
   (``method="aligned"``, :mod:`.rows`, :mod:`..refine.cut`) the band's faces are cut along each
   wrinkle's rows (the line itself, the crests and the few others its profile needs) and across
   the line; the line is first densified onto the surface (:func:`.rows.densify`, 4 samples per
   width), so that the groove bottom lies on mesh edges. With ``method="bisect"``: a
   per-vertex target edge length on the band vertices and longest-edge bisection (:func:`..refine.plan.plan_refinement`, by default with
   smooth placement of the new vertices). Where the profile is steep (surface distance up to
   ``groove * width`` plus the local edge length ``h``, so that the corners of every face the
   line crosses count) the target is ``groove * width / (1.5 * resolution)``: 1.5 edges across
   the groove's flank at the default resolution 1 (0.2 width for the default groove 0.3);
   on the broad shoulders beyond it is ``width / (2 * resolution)``. The sine profile is
   steep everywhere: ``width / (6 * resolution)`` over the whole band. Band vertices around which the erosion is zero within
   an edge length (straight distance to the line at least ``width`` plus the longest band edge,
   or that far beyond the plane across an end, where the taper is 0) get no target: edges
   from them toward the profile are cut down by their other end's target, and nothing is added
   where nothing moves. Where bands overlap
   the smallest target wins. Why these lengths: linear interpolation of ``f`` over an edge of
   ``s`` (in units of the width) errs by up to ``s^2 max|f''| / 8``; in the groove ``|f''|`` reaches
   ``6 / groove^2`` (times 1/peak), on the shoulders at most 8, so ``groove / 1.5`` there and ``1/2``
   here keep the shoulders' bound at 3/4 of the groove's (tests/core/test_wrinkle_refine_quality.py
   checks that the largest depth error stays the groove's).
   The per-vertex targets cannot localise refinement below the base
   mesh's own spacing: on a mesh much coarser than the width, every face the line crosses is
   refined whole. (A forehead line of the hm08 head, 9 cm long and 3.5 mm wide on 5 mm
   quads, adds about 15 000 vertices at resolution 1; the count grows with ``resolution^2``.
   Rendered close up, resolution 1 shows slight unevenness along the lit rim of the groove;
   2 removes it at four times the vertices.)
4. the erosion of each wrinkle on its band vertices and on the new vertices interpolated from
   them (bands may overlap: a new vertex is evaluated for every wrinkle it belongs to; the
   transition ring's vertices for the nearest line), evaluated at the refined positions, with the refined mesh's normals (only used to tell
   the sides apart), combined by :func:`.erosion.combine`;
5. the fold-over check of each wrinkle on the refined faces it moves (:mod:`.erosion`):
   a depth that would fold is refused, naming the wrinkle and the largest safe depth.

Everything is validated before any work is returned; nothing here changes the input arrays.
The result, :class:`WrinkleAging`, is the "aging record": the plan, the erosion per vertex of
the refined mesh and a report per wrinkle. It applies to the base mesh and to every derived
head of the same topology (:func:`apply_aging`): replay the plan on that head, then move each
vertex by ``erosion * normal`` along :func:`displacement_normals` made from that head's own
vertex normals (the paper's section 3: factors computed once on the base, applied to every
derived model). New vertices move along the interpolation of their base vertices' normals, not
along the refined mesh's normals, which are constant over each old face and jump at its edges
(with them the crease shows facets, and small faces fold over where the base normals turn fast,
as on eyelids, lips and neck folds).

Lengths (depth, width, taper, points) are in the mesh's object units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import mesh as _mesh
from .. import surface as _s
from ..errors import HeadagingError, check_format
from ..refine import plan as _refine
from ..surface import prepare_surface
from . import erosion as _e
from .bands import (
    Patch,
    band_targets,
    base_edges_split,
    check_band_faces,
    longest_edge,
    new_vertices_of,
    unit_rows,
)
from .rows import aligned_plan, planned_path
from .spec import WrinkleError, WrinkleSpec  # noqa: F401 (WrinkleSpec: part of this module's API)

RECORD_FORMAT = "headaging.wrinkle_aging"
RECORD_VERSION = 1
MAX_TILT_DEG = 80.0
METHODS = ("aligned", "bisect")
DEFAULT_METHOD = "aligned"


class FoldOverError(WrinkleError):
    """The requested depth would fold the displaced crests over.

    ``wrinkle`` names the wrinkle, ``safe_depth`` is the largest depth that does not fold.
    """

    def __init__(self, message, wrinkle="", safe_depth=None):
        super().__init__(message)
        self.wrinkle = wrinkle
        self.safe_depth = safe_depth


@dataclass
class WrinkleAging:
    """The aging record: refinement plan, erosion per refined vertex, report per wrinkle."""

    plan: _refine.RefinementPlan
    erosion: np.ndarray  # (n + plan.n_new_verts,) float64, object units
    # per wrinkle report dicts; their "seconds" hold path, band, factors and fold_check of that wrinkle
    # and "refine", its share (by vertices added) of the one joint refinement plan
    wrinkles: list = field(default_factory=list)
    specs: list = field(default_factory=list)  # WrinkleSpec.to_dict() of every spec given
    seconds: dict = field(
        default_factory=dict
    )  # stages shared by all wrinkles: prepare, refine (joint), total
    _moved: np.ndarray | None = field(default=None, repr=False, compare=False)
    # per enabled wrinkle name: (vertex ids, erosion) before combining; kept only in memory
    parts: dict = field(default_factory=dict, repr=False, compare=False)

    def erosion_of(self, names):
        """The combined erosion (n + p,) of the named wrinkles only (same rule as :attr:`erosion`).

        Available on a freshly planned record (the per-wrinkle parts are not serialised).
        """
        missing = [nm for nm in names if nm not in self.parts]
        if missing:
            raise WrinkleError(f"no erosion kept for wrinkle(s) {', '.join(missing)} in this aging record")
        return _e.combine([self.parts[nm] for nm in names], len(self.erosion))

    @property
    def n_base_verts(self):
        return self.plan.n_base_verts

    @property
    def moved(self):
        """Sorted int64 indices (into the refined mesh) of the vertices with non-zero erosion."""
        if self._moved is None:
            self._moved = np.flatnonzero(self.erosion)
        return self._moved

    def to_dict(self):
        """JSON-ready dict; :meth:`from_dict` gives back an equal record (floats exact)."""
        nz = self.moved
        return {
            "format": RECORD_FORMAT,
            "version": RECORD_VERSION,
            "plan": self.plan.to_dict(),
            "erosion": {
                "size": int(len(self.erosion)),
                "indices": nz.tolist(),
                "values": [float(x) for x in self.erosion[nz]],
            },
            "wrinkles": [dict(w) for w in self.wrinkles],
            "specs": [dict(s) for s in self.specs],
            "seconds": dict(self.seconds),
        }

    @classmethod
    def from_dict(cls, d):
        check_format(d, RECORD_FORMAT, RECORD_VERSION, "wrinkle aging record")
        plan = _refine.RefinementPlan.from_dict(d["plan"])
        try:
            er = d["erosion"]
            size = int(er["size"])
            idx = np.asarray(er["indices"], dtype=np.int64).reshape(-1)
            val = np.asarray(er["values"], dtype=np.float64).reshape(-1)
        except (KeyError, TypeError, ValueError) as exc:
            raise HeadagingError(f"wrinkle aging record: erosion is malformed ({exc})") from None
        if (
            size != plan.n_base_verts + plan.n_new_verts
            or len(idx) != len(val)
            or (len(idx) and (idx.min() < 0 or idx.max() >= size))
        ):
            raise HeadagingError("wrinkle aging record: erosion does not match its refinement plan")
        if not np.isfinite(val).all():
            k = int(np.flatnonzero(~np.isfinite(val))[0])
            raise HeadagingError(
                f"wrinkle aging record: erosion.values[{k}] is {val[k]!r}, not a finite number"
            )
        erosion = np.zeros(size)
        erosion[idx] = val
        return cls(
            plan=plan,
            erosion=erosion,
            wrinkles=[dict(w) for w in d.get("wrinkles", [])],
            specs=[dict(s) for s in d.get("specs", [])],
            seconds=dict(d.get("seconds", {})),
        )


def refine_topology(surface):
    """The refinement helper's per-mesh tables, built once and kept on the surface."""
    if surface._refine_topology is None:  # a SurfaceMesh made by hand
        surface._refine_topology = _refine.prepare_refinement(
            surface.n, surface.face_verts, surface.face_starts
        )
    return surface._refine_topology


def plan_wrinkle_aging(
    V,
    face_verts,
    face_starts,
    specs,
    *,
    refine=True,
    surface=None,
    progress=None,
    max_tilt_deg=MAX_TILT_DEG,
    smooth=True,
    method=DEFAULT_METHOD,
):
    """Plan the aging of a mesh by the wrinkles ``specs`` (see the module notes).

    Parameters
    ----------
    V : (n, 3) float positions; face_verts, face_starts : faces (triangles and quads where refined).
    specs : list of :class:`WrinkleSpec` (or their dicts); disabled ones are reported and skipped.
    refine : plan the local refinement (False: an empty plan, the band keeps its edges).
    surface : a :class:`~.surface.SurfaceMesh` of this mesh to reuse (else prepared here).
    progress : optional ``progress(fraction, message)`` callback.
    max_tilt_deg : fold-over limit (degrees a displaced face may turn).
    smooth : place new vertices on the refinement's smooth curves and patches through the old
        faces (:mod:`..refine.smooth`) rather than on the flat old faces, which smooth shading
        shows as facets where the base mesh is coarse. The aligned cut evaluates the erosion at
        the flat positions (where each row's distance to the line holds exactly, the groove
        bottom 0) and then places the vertices smoothly; bisection evaluates it at the smooth ones.
    method : ``"aligned"`` (cut the faces along the rows the profile needs, :mod:`.rows` and
        :mod:`..refine.cut`) or ``"bisect"`` (longest-edge bisection to the target edge lengths).

    Returns :class:`WrinkleAging`. Raises :class:`WrinkleError` / :class:`MeshError` (both
    :class:`HeadagingError`) naming the wrinkle and the problem; the input is never changed.
    """
    t_start = time.perf_counter()
    report = progress or (lambda fraction, message: None)
    specs = [WrinkleSpec.from_dict(s) for s in specs]
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        dup = next(x for x in names if names.count(x) > 1)
        raise WrinkleError(f"two wrinkles are named '{dup}'; names must be unique")
    for s in specs:
        s.validate()
    if method not in METHODS:
        raise HeadagingError(f"unknown refinement method {method!r}; choose one of {', '.join(METHODS)}")
    t = time.perf_counter()
    if surface is None:
        surface = prepare_surface(V, face_verts, face_starts)
    elif surface.n != len(V) or len(surface.face_starts) != len(face_starts):
        raise HeadagingError("the prepared surface belongs to another mesh")
    seconds = {"prepare": time.perf_counter() - t}
    lines, rows, targets = _lines_and_bands(surface, [s for s in specs if s.enabled], report, method)
    report(0.6, "refinement plan")
    t = time.perf_counter()
    plan, flat, touched, note = _joint_plan(surface, lines, targets, refine, smooth, method)
    for row in rows:  # the method that ran, and why when it is not the one asked for
        row.update({"refine": "bisect", "refine_note": note} if note else {"refine": method})
    seconds["refine"] = time.perf_counter() - t
    parts, owner = _erosions(surface, *flat, lines, rows, touched, report, max_tilt_deg)
    _count_added(surface, plan, rows, owner, seconds["refine"])
    erosion = _e.combine(parts, surface.n + plan.n_new_verts)
    if len(parts) == 1 and (parts[0][0][1:] > parts[0][0][:-1]).all():  # one wrinkle: ids already sorted
        moved = parts[0][0][parts[0][1] != 0]
    else:
        moved = (
            np.unique(np.concatenate([ids[e != 0] for ids, e in parts])) if parts else np.zeros(0, np.int64)
        )
    it = iter(rows)
    out_rows = [next(it) if s.enabled else {"name": s.name, "enabled": False} for s in specs]
    seconds["total"] = time.perf_counter() - t_start
    report(1.0, "done")
    return WrinkleAging(
        plan=plan,
        erosion=erosion,
        wrinkles=out_rows,
        specs=[s.to_dict() for s in specs],
        seconds=seconds,
        _moved=moved[erosion[moved] != 0],
        parts={row["name"]: part for row, part in zip(rows, parts)},
    )


def _lines_and_bands(surface, active, report, method="bisect"):
    """Line, band and target edge lengths of every enabled wrinkle: ``(lines [(spec, path, line,
    band verts)], report rows, targets [(verts, lengths)])``."""
    lines, rows, targets, shared = [], [], [], {}
    for i, s in enumerate(active):
        report(0.6 * i / max(len(active), 1), f"wrinkle '{s.name}': path and band")
        t0 = time.perf_counter()
        path = _shared_path(surface, s, method, shared)
        line = _e.Polyline(path.points)
        t1 = time.perf_counter()
        h = longest_edge(surface, path.faces)
        verts, dist, visited = _e.band(surface, line, path.faces, 1.1 * s.width + h)
        h_band = check_band_faces(surface, verts, s.name)
        t2 = time.perf_counter()
        lines.append((s, path, line, verts))
        targets.append(
            band_targets(
                s, line, surface.V[verts], verts, dist, h, h_band, d=line.closest_of(surface.V, verts)[0]
            )
        )
        rows.append(
            {
                "name": s.name,
                "enabled": True,
                "path_length": path.length,
                "control_points": int(len(path.controls)),
                "band_vertices": int(len(verts)),
                "band_visited": int(visited + path.visited),
                "seconds": {"path": t1 - t0, "band": t2 - t1},
            }
        )
    return lines, rows, targets


def _shared_path(surface, s, method, shared):
    """:func:`.rows.planned_path` of ``s``; for the aligned cut, wrinkles with the same control points
    (a preset's young and old width) share the first one's line, so their rows are cut as one field."""
    if method != "aligned":
        return planned_path(surface, s, method)
    pts = s.vertices if s.vertices is not None else s.points
    key = (s.vertices is not None, np.asarray(pts).tobytes())
    if key not in shared:
        shared[key] = planned_path(surface, s, method)
    return shared[key]


def _joint_plan(surface, lines, targets, refine, smooth, method):
    """One refinement plan for all bands (empty when not ``refine``), (the plan to evaluate the erosion
    on: the same, or for the aligned cut the same with its new vertices flat, on the rows exactly;
    the vertices taken onto rows), the band vertices (sorted) and a note ("" or why the aligned cut
    was refused, :func:`.rows.cut_defect`, and bisection ran instead)."""
    if len(lines) == 1:  # a band is sorted and distinct already
        touched = lines[0][3]
    else:
        touched = np.unique(np.concatenate([ln[3] for ln in lines])) if lines else np.zeros(0, np.int64)
    if refine and lines and method == "aligned":
        plan, flat, on_row, defect = aligned_plan(surface, lines, smooth, refine_topology(surface))
        if not defect:
            touched = np.union1d(
                touched, _s.unique_ints(_s.face_corners(surface, plan.removed_faces)[1], surface.n)
            )
            # the erosion is a function of the distance to the line: evaluated where each row was
            # cut (its level exactly, the groove bottom 0), then carried by the smooth placement
            return plan, (flat, on_row), touched, ""
        note = f"aligned refinement refused ({defect}); refined by bisection instead"
        return (*_joint_plan(surface, lines, targets, refine, smooth, "bisect")[:3], note)
    elif refine and lines:
        max_edge = (np.concatenate([v for v, _ in targets]), np.concatenate([t for _, t in targets]))
        plan = _refine.plan_refinement(
            surface.V,
            surface.face_verts,
            surface.face_starts,
            max_edge,
            topology=refine_topology(surface),
            smooth=smooth,
        )
    else:
        plan = _refine.empty_plan(
            surface.V, surface.face_verts, surface.face_starts, topology=refine_topology(surface)
        )
    return plan, (plan, [None] * len(lines)), touched, ""


def _erosions(surface, plan, on_row, lines, rows, touched, report, max_tilt_deg):
    """Erosion of every wrinkle on its band and new vertices, fold-checked: ``(parts [(ids, e)],
    owner (p,) the wrinkle each new vertex is counted under, the nearest line)``. ``on_row``: per
    wrinkle None or (vertex ids, row levels) of the vertices its cut took onto a row."""
    n, p = surface.n, plan.n_new_verts
    patch = Patch(surface, plan, touched) if lines else None
    touch = new_vertices_of(plan, patch, lines) if p else [None] * len(lines)
    near = np.full((len(lines), p), np.inf)  # distance of each new vertex to each line it belongs to
    parts = []
    for (s, _path, line, verts), row in zip(lines, rows):
        report(0.7 + 0.3 * len(parts) / len(lines), f"wrinkle '{s.name}': erosion")
        t0 = time.perf_counter()
        i = len(parts)
        new = n + np.flatnonzero(touch[i]) if p else np.zeros(0, np.int64)
        ids = np.concatenate([verts, new])
        loc = patch.local(ids)
        e, d = _line_erosion(surface, patch, s, line, verts, loc, ids, on_row[i])
        near[i, new - n] = d[len(verts) :]
        t1 = time.perf_counter()
        _check_folds(patch, s, loc, e, max_tilt_deg)
        parts.append((ids, e))
        row["max_displacement"] = float(np.abs(e).max(initial=0.0))
        row["seconds"].update({"factors": t1 - t0, "fold_check": time.perf_counter() - t1})
    owner = np.argmin(near, axis=0) if lines else np.zeros(p, np.int64)  # counted under the nearest line
    return parts, owner


def _count_added(surface, plan, rows, owner, refine_seconds):
    """Fill each report row's vertices and base edges added and its share of the joint plan's time."""
    p = plan.n_new_verts
    for i, row in enumerate(rows):
        mine = np.flatnonzero(owner == i)
        row["vertices_added"] = int(len(mine))
        row["edges_split"] = base_edges_split(surface, plan, mine)
        # the one joint plan's time, shared by the vertices each wrinkle added (sums to the joint time)
        share = len(mine) / p if p else 1.0 / len(rows)
        sec = row["seconds"]
        row["seconds"] = {
            "path": sec["path"],
            "band": sec["band"],
            "refine": refine_seconds * share,
            "factors": sec["factors"],
            "fold_check": sec["fold_check"],
        }


def _line_erosion(surface, patch, s, line, verts, loc, ids, on_row=None):
    """Erosion (t,) and distance to the line (t,) of the patch vertices ``loc`` (band first; their
    ids ``ids``, sorted); ``on_row`` (ids, levels): vertices whose distance is a row's level."""
    X = np.take(patch.X, loc, axis=0)
    # the band's closest points are known from the band search (the same positions)
    known = line.closest_of(surface.V, verts)
    fresh = line.closest(X[len(verts) :])
    near_pts = tuple(np.concatenate([a, b]) for a, b in zip(known, fresh))
    if on_row is not None and len(on_row[0]):
        at = np.minimum(np.searchsorted(ids, on_row[0]), len(ids) - 1)
        hit = ids[at] == on_row[0]
        near_pts[0][at[hit]] = np.abs(on_row[1][hit])
    return s.erosion(X, np.take(patch.N, loc, axis=0), line, return_distance=True, closest=near_pts)


def _check_folds(patch, s, loc, e, max_tilt_deg):
    """Raise :class:`FoldOverError` when erosion ``e`` at patch vertices ``loc`` turns a face too far."""
    moved = loc[e != 0]
    if len(moved) and s.depth > 0:
        fv, fs = patch.faces_touching(moved)
        el = np.zeros(len(patch.ids))
        el[loc] = e
        scale, tilt = _e.max_safe_scale(patch.X, patch.N, el, fv, fs, max_tilt=max_tilt_deg)
        if scale < 1.0:
            raise FoldOverError(
                f"wrinkle '{s.name}': depth {s.depth:.4g} would fold the crests over (a face would turn "
                f"{tilt:.0f} degrees, more than {max_tilt_deg:g}); the largest safe depth here is "
                f"{s.depth * scale:.4g} (or make the wrinkle wider)",
                wrinkle=s.name,
                safe_depth=s.depth * scale,
            )


def displace(V, normals, erosion, **kwargs):
    """``V + erosion[:, None] * normals`` (see :func:`.erosion.displace`)."""
    return _e.displace(V, normals, erosion, **kwargs)


def displacement_normals(plan, base_normals):
    """Directions to displace the refined mesh along, (n + p, 3) unit.

    Base vertices keep ``base_normals`` (n, 3), the mesh's own vertex normals (Blender's, or
    :func:`.mesh.vertex_normals`); a new vertex takes the normalised interpolation of its base
    vertices' normals by the plan's weights. The refined faces are flat pieces of the old ones,
    so the refined mesh's own normals are constant inside each old face and jump at its edges
    and corners; displacing along them would give the crease facets and, where the base
    normals turn quickly (eyelids, lips, neck folds), fold small faces over. The interpolated
    normals vary smoothly, and on a derived head they are that head's own normals interpolated.
    """
    base_normals = np.asarray(base_normals, dtype=np.float64)
    if plan.n_new_verts == 0:
        return base_normals.copy()
    return np.concatenate([base_normals, unit_rows(plan.vert_weights @ base_normals)])


def displaced_groups(plan, base_normals, V2, groups):
    """Positions of each group's shape: ``([(key, V2 + erosion * normal (n+p, 3))], max displacement)``.

    V2 (n+p, 3): the refined, undisplaced mesh; base_normals (n, 3): the base mesh's unit vertex
    normals (:func:`displacement_normals` interpolates them); groups: ``[(key, erosion (n+p,))]``.
    The max displacement is that of all groups together (object units): every group moves along
    the same unit normals, so together they move by the summed erosion.
    """
    normals = displacement_normals(plan, base_normals)
    shapes = [(name, displace(V2, normals, e)) for name, e in groups]
    moved = np.abs(sum(e for _, e in groups)) * np.linalg.norm(normals, axis=1)
    return shapes, float(np.max(moved, initial=0.0))


def apply_aging(aging, V, face_verts, face_starts, normals=None):
    """Age a mesh of the record's base topology: ``(V2 (n+p, 3), fv2, fs2)``.

    Replays the plan (refusing another topology with :class:`TopologyMismatch`) and moves every
    vertex by its erosion along :func:`displacement_normals` built from ``normals`` (n, 3), the
    mesh's own vertex normals (default: area-weighted, :func:`.mesh.vertex_normals`).
    """
    _refine.check_topology(aging.plan, len(V), face_verts, face_starts)
    V2 = _refine.apply_positions(aging.plan, V)
    fv2, fs2 = _refine.apply_faces(aging.plan, face_verts, face_starts)
    if normals is None:
        normals = _mesh.vertex_normals(V, face_verts, face_starts)
    N2 = displacement_normals(aging.plan, normals)
    return _e.displace(V2, N2, aging.erosion), fv2, fs2
