"""How the transition ring of the line-aligned cut tilts the shading at the band's rim (issue 14).

Faces just outside a wrinkle band receive many new vertices along one side (the band's cuts end
there) and are fanned from a far old corner into long thin triangles. Such a triangle's plane
follows a chord that runs under the curved skin, so it leans away from the surface's normal by
about half the chord times the curvature; Blender's angle-weighted vertex normal at each vertex on
that side takes about half its weight from the fan, and the lean changes from vertex to vertex
along the side (the streaks and triangular patches of the close-up renders).

Measure, numpy only: for every new vertex lying on a base edge (two weights in the flat plan),
the largest angle between the plane of a triangle around it and the interpolated base normal there
(``displacement_normals``), and the longest side of those triangles. The line is the issue-14
forehead line on the hm08 head (width 0.03, depth 0.006 decimetres), smooth placement, no
displacement.
"""

import numpy as np
import pytest

from headaging_addon.core.refine import plan as refine
from headaging_addon.core.wrinkles.plan import WrinkleSpec, displacement_normals, plan_wrinkle_aging

from .test_crease_shading import SPEC, sample_head

_CACHE = {}


def rim_tilt(plan, flat_plan, V, N):
    """``(tilt (e,) degrees, reach (e,) mm)`` at the new vertices on base edges: the largest lean of a
    triangle around each from the interpolated normal, and the longest side of those triangles."""
    n = len(V)
    V2 = refine.apply_positions(plan, V)
    N0 = displacement_normals(plan, N)
    N0 /= np.linalg.norm(N0, axis=1, keepdims=True)
    T = plan.face_verts.reshape(-1, 3)
    FN = np.cross(V2[T[:, 1]] - V2[T[:, 0]], V2[T[:, 2]] - V2[T[:, 0]])
    FN /= np.linalg.norm(FN, axis=1, keepdims=True)
    longest = np.linalg.norm(V2[T] - V2[np.roll(T, 1, axis=1)], axis=2).max(axis=1)
    W = flat_plan.vert_weights.tocsr()
    on_edge = n + np.flatnonzero(np.diff(W.indptr) == 2)
    tri, v = np.repeat(np.arange(len(T)), 3), T.reshape(-1)
    keep = np.isin(v, on_edge)
    lean = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", FN[tri[keep]], N0[v[keep]]), -1.0, 1.0)))
    tilt, reach = np.zeros(len(V2)), np.zeros(len(V2))
    np.maximum.at(tilt, v[keep], lean)
    np.maximum.at(reach, v[keep], longest[tri[keep]])
    return tilt[on_edge], reach[on_edge] * 100.0  # decimetres -> mm


@pytest.fixture
def measured(hm08_dir):
    if not _CACHE:
        m, N, surf = sample_head(hm08_dir)
        spec = WrinkleSpec(**SPEC)
        for method in ("aligned", "bisect"):
            plans = [
                plan_wrinkle_aging(
                    m.V, m.face_verts, m.face_starts, [spec], surface=surf, method=method, smooth=smooth
                ).plan
                for smooth in (True, False)
            ]
            _CACHE[method] = rim_tilt(plans[0], plans[1], m.V, N)
    return _CACHE


def test_bisection_leans_little_at_its_new_edge_vertices(measured):
    # measured: tilt p95 4.15 degrees (p99 5.5), longest side p95 3.5 mm (2,388 vertices on edges)
    tilt, reach = measured["bisect"]
    assert len(tilt) > 1000
    assert np.percentile(tilt, 95) < 5.0
    assert np.percentile(reach, 95) < 5.0


def test_aligned_transition_leans_no_more_than_halfway_to_bisection(measured):
    # measured: tilt p95 5.74 degrees, longest side p95 7.68 mm (602 vertices on edges) with the
    # long pieces beside the band fanned from centre points (core.refine.cutcentre) and the slower
    # graded splits on long sides; 6.1 and 12.2 before them, 8.4 and 14.2 before the graded
    # transition (core.refine.cutgrade)
    tilt, reach = measured["aligned"]
    assert len(tilt) > 300
    assert np.percentile(tilt, 95) <= 6.0
    assert np.percentile(reach, 95) <= 8.0
