"""How a refined, displaced crease shades: the normals a renderer interpolates against the crease's own.

A renderer shades a smooth mesh with vertex normals interpolated inside each triangle; Blender's
vertex normal is the sum of the normals of the faces around the vertex, each weighted by the
vertex's corner angle in it (:func:`angle_normals`, within 0.03 degrees of Blender's on the sample
head). The crease asks for the normal of the displaced surface ``S(x) = x + e(x) n0(x)``, which to
first order in ``e`` is ``n0 - grad e`` (``grad e``: the erosion's gradient in the tangent plane,
by central differences of the wrinkle's own erosion function). The angle between the two, at
points spread over every triangle near the middle of the line, is the shading error: where it
changes quickly from row to row or triangle to triangle, a grazing light shows steps and streaks.

The line is the issue-14 forehead line on the hm08 head (width 0.03, depth 0.006 decimetres). The
errors are gathered by distance from the line in widths: the groove (up to the crest, 0.3), the
outer slope (0.3 to 1) and the skin beside the band (1 to 1.6, where the erosion is 0).
"""

import numpy as np
import pytest

from headaging_addon.core import mesh as cmesh
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.refine import plan as refine
from headaging_addon.core.surface import prepare_surface
from headaging_addon.core.wrinkles import erosion as E
from headaging_addon.core.wrinkles.plan import WrinkleSpec, displacement_normals, plan_wrinkle_aging
from headaging_addon.core.wrinkles.rows import planned_path

FOREHEAD = [[-0.423, 7.94, 1.263], [0.0, 8.0, 1.395], [0.423, 7.94, 1.263]]
SPEC = dict(name="forehead", points=FOREHEAD, depth=0.006, width=0.03, taper=0.15)
ZONES = {"groove": (0.0, 0.3), "outer slope": (0.3, 1.0), "beside": (1.0, 1.6)}
_CACHE = {}
_HEAD = {}


def angle_normals(V, fv, fs):
    """Unit vertex normals (n, 3) as Blender computes them for smooth shading: face normals
    (Newell) summed over the corners of each vertex, weighted by the corner's angle (radians)."""
    FN = cmesh.face_normals(V, fv, fs)
    sizes = np.diff(fs)
    face = np.repeat(np.arange(len(sizes)), sizes)
    place = np.arange(len(fv)) - fs[face]
    nxt = fv[fs[face] + (place + 1) % sizes[face]]
    prv = fv[fs[face] + (place - 1) % sizes[face]]
    a, b = V[nxt] - V[fv], V[prv] - V[fv]
    cos = np.einsum("ij,ij->i", a, b) / np.maximum(
        np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300
    )
    w = FN[face] * np.arccos(np.clip(cos, -1.0, 1.0))[:, None]
    N = np.stack([np.bincount(fv, w[:, k], minlength=len(V)) for k in range(3)], axis=1)
    return cmesh.unit(N)


def sample_head(hm08_dir):
    """The hm08 head, its Blender shading normals and its surface, read and prepared once:
    ``(mesh, N (n, 3), SurfaceMesh)``."""
    if "head" not in _HEAD:
        m = read_obj(hm08_dir / "head_skin.obj")
        N = angle_normals(m.V, m.face_verts, m.face_starts)
        _HEAD["head"] = m, N, prepare_surface(m.V, m.face_verts, m.face_starts)
    return _HEAD["head"]


def shading_errors(spec, line, aging, V, fv, fs, N, V_eval):
    """``(t (s,), error (s,) degrees)`` at points inside the triangles of the aged mesh near the middle
    of ``line``: ``t`` the distance to the line in widths, ``error`` the angle between the
    interpolated angle-weighted vertex normals of the aged mesh and the displaced surface's normal.

    ``V``, ``fv``, ``fs``, ``N``: the base mesh and its unit vertex normals (n, 3); ``V_eval``
    (n + p, 3): where the plan evaluated the erosion (the flat positions for the aligned cut, the
    placed ones for bisection), so the expected normal belongs to the erosion the vertices carry.
    """
    plan = aging.plan
    V2 = refine.apply_positions(plan, V)
    fv2, fs2 = refine.apply_faces(plan, fv, fs)
    N0 = displacement_normals(plan, N)
    Vd = E.displace(V2, N0, aging.erosion)
    Ns = angle_normals(Vd, fv2, fs2)
    T, _ = cmesh.triangulate(fv2, fs2)
    bary = np.array([[1, 1, 1], [4, 1, 1], [1, 4, 1], [1, 1, 4], [2, 2, 0], [0, 2, 2], [2, 0, 2]]) / 6.0
    X = np.einsum("sb,tbc->tsc", bary, V_eval[T]).reshape(-1, 3)
    d, _, arc, _ = line.closest(X)
    keep = (d < 1.6 * spec.width) & (arc > 0.2 * line.length) & (arc < 0.8 * line.length)
    X = X[keep]
    n0 = cmesh.unit(np.einsum("sb,tbc->tsc", bary, N0[T]).reshape(-1, 3)[keep])
    shade = cmesh.unit(np.einsum("sb,tbc->tsc", bary, Ns[T]).reshape(-1, 3)[keep])
    # the erosion's gradient in the tangent plane of n0, by central differences
    u = cmesh.unit(np.cross(n0, np.where(np.abs(n0[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])))
    v = np.cross(n0, u)
    h = 0.005 * spec.width
    grad = np.zeros_like(X)
    for axis in (u, v):
        ep = spec.erosion(X + h * axis, n0, line)
        em = spec.erosion(X - h * axis, n0, line)
        grad += ((ep - em) / (2 * h))[:, None] * axis
    expected = cmesh.unit(n0 - grad)
    err = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", shade, expected), -1.0, 1.0)))
    return d[keep] / spec.width, err


def zone_p95(t, err):
    """The 95th percentile of the error (degrees) in each of :data:`ZONES`."""
    return {z: float(np.percentile(err[(t >= lo) & (t < hi)], 95)) for z, (lo, hi) in ZONES.items()}


def _measure(m, N, surf, method, **settings):
    """``(zone_p95, vertices added)`` of the line planned by ``method`` (``settings`` override SPEC)."""
    spec = WrinkleSpec(**dict(SPEC, **settings))
    line = E.Polyline(planned_path(surf, spec, "aligned").points)
    aging = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, [spec], surface=surf, method=method)
    assert {w["refine"] for w in aging.wrinkles} == {method}
    evaluated = aging
    if method == "aligned":  # the erosion was evaluated at the flat positions
        evaluated = plan_wrinkle_aging(
            m.V, m.face_verts, m.face_starts, [spec], surface=surf, method=method, smooth=False
        )
    V_eval = refine.apply_positions(evaluated.plan, m.V)
    t, err = shading_errors(spec, line, aging, m.V, m.face_verts, m.face_starts, N, V_eval)
    return zone_p95(t, err), aging.plan.n_new_verts


@pytest.fixture
def measured(hm08_dir):
    if not _CACHE:
        m, N, surf = sample_head(hm08_dir)
        for method in ("aligned", "bisect"):
            _CACHE[method] = _measure(m, N, surf, method)
        _CACHE["bisect fine"] = _measure(m, N, surf, "bisect", resolution=2.0)
    return _CACHE


def test_the_measure_falls_as_bisection_refines(measured):
    # measured (p95, degrees): outer slope 8.3 at resolution 1 (23,644 vertices added), 3.5 at 2
    # (90,722), 3.2 at 4; beside the band 3.5-3.6 at every resolution (the placed surface's own
    # normals against the interpolated base normals: the floor of the measure)
    coarse, fine = measured["bisect"][0], measured["bisect fine"][0]
    assert all(np.isfinite(v) and v > 0.0 for v in coarse.values())
    assert fine["outer slope"] < coarse["outer slope"] - 2.0
    assert fine["groove"] < coarse["groove"]


def test_aligned_crease_shades_its_outer_slope_as_well_as_bisection(measured):
    # measured (p95, degrees): aligned 5.6 (2,005 vertices added; 17.2 with one strip beyond the crest,
    # 1,442 vertices), bisect 8.3 (23,644)
    assert measured["aligned"][0]["outer slope"] <= measured["bisect"][0]["outer slope"] + 0.5
