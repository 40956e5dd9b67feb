"""The aligned cut (``method="aligned"``) where the bands of different wrinkle lines overlap and cross.

Cases: the wrinkle presets of Age Head on the hm08 heads (every line at its young width and, where it
widens with age, at its old width, as the service adds them: 46 wrinkles whose bands overlap at the
forehead, the glabella and the crow's feet), and seeded random sets of crossing lines of different
widths (some at two widths). For each, the refined mesh must be usable: no triangle with a repeated
corner and no directed edge used twice (:func:`~headaging_addon.core.wrinkles.rows.cut_defect`),
every edge in one or two faces and an edge in one lying on a base boundary edge (conforming, no
T-junction), no triangle without area, and the corner weights (UVs) putting every corner where its
vertex is. And the planner must keep the aligned cut (no fallback to bisection).

The plan does not depend on the wrinkles' depths; the planner's fold check does, so the presets are
planned at a quarter of their full depth (Age Head lowers a depth the fold check refuses and retries).
"""

import functools

import numpy as np
import pytest

from headaging_addon.core import landmarks as lm
from headaging_addon.core import mesh as cmesh
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.refine import cutpoly
from headaging_addon.core.refine import plan as refine
from headaging_addon.core.refine.faces import corner_angles
from headaging_addon.core.surface import prepare_surface
from headaging_addon.core.wrinkles.plan import WrinkleSpec, plan_wrinkle_aging
from headaging_addon.core.wrinkles.presets import preset_wrinkles
from headaging_addon.core.wrinkles.rows import cut_defect

DERIVED = [
    "head_asian_male_young.obj",
    "head_caucasian_female_old.obj",
    "head_caucasian_female_young.obj",
    "head_caucasian_male_old.obj",
    "head_caucasian_male_young.obj",
]


@functools.lru_cache(maxsize=8)
def _head(path):
    m = read_obj(path)
    return m, prepare_surface(m.V, m.face_verts, m.face_starts)


def preset_specs(m, sex="male", seed=0, depth_scale=0.25):
    """The presets as Age Head adds them: each line at its width, and at its old width when it grows."""
    N = cmesh.vertex_normals(m.V, m.face_verts, m.face_starts)
    found, skipped = preset_wrinkles(m.V, N, lm.load_hm08_defaults(), sex, metres_per_unit=0.1, seed=seed)
    assert not skipped
    specs = []
    for w in found:
        depth = depth_scale * w.depth
        specs.append(WrinkleSpec(**w.spec_dict(depth)))
        if w.grows:
            specs.append(WrinkleSpec(**w.wide_spec_dict(depth)))
    return specs


def stress_specs(m, seed, count=12):
    """``count`` random lines 0.25-0.6 apart end to end on the front of the face (forehead to upper
    lip), widths 0.015-0.08 (1.5-8 mm), four in ten also at 1.4 times their width."""
    rng = np.random.default_rng(seed)
    N = cmesh.vertex_normals(m.V, m.face_verts, m.face_starts)
    V = m.V
    pool = np.flatnonzero((N[:, 2] > 0.6) & (V[:, 1] > 6.9) & (V[:, 1] < 8.1) & (np.abs(V[:, 0]) < 0.5))
    specs = []
    for i in range(count):
        a = int(rng.choice(pool))
        d = np.linalg.norm(V[pool] - V[a], axis=1)
        b = int(rng.choice(pool[(d > 0.25) & (d < 0.6)]))
        w = float(rng.uniform(0.015, 0.08))
        specs.append(WrinkleSpec(name=f"s{i}", vertices=[a, b], depth=0.001, width=w, taper=0.1))
        if rng.random() < 0.4:
            specs.append(
                WrinkleSpec(name=f"s{i} wide", vertices=[a, b], depth=0.001, width=1.4 * w, taper=0.1)
            )
    return specs


def smallest_angle(plan, V):
    """Smallest angle (degrees) of the plan's added triangles, flat placement."""
    T = plan.face_verts.reshape(-1, 3)
    return float(np.degrees(corner_angles(np.ascontiguousarray(V[T].transpose(2, 1, 0))).min()))


def assert_usable(m, aging):
    """The checks of the module notes on a :class:`WrinkleAging` planned by the aligned cut with the
    flat placement; returns the refined positions."""
    plan = aging.plan
    assert [row["refine"] for row in aging.wrinkles] == ["aligned"] * len(aging.wrinkles)
    assert not any(row.get("refine_note") for row in aging.wrinkles)
    assert cut_defect(plan) == ""
    fv2, fs2 = refine.apply_faces(plan, m.face_verts, m.face_starts)
    E, _, counts = cmesh.unique_edges(fv2, fs2)
    assert counts.max() == 2
    bE, _, bc = cmesh.unique_edges(m.face_verts, m.face_starts)
    boundary = {tuple(e) for e in np.sort(bE[bc == 1], axis=1).tolist()}
    n, W = len(m.V), plan.vert_weights.tocsr()

    def support(v):
        return {v} if v < n else set(W.indices[W.indptr[v - n] : W.indptr[v - n + 1]].tolist())

    for a, b in E[counts == 1].tolist():  # a piece of a base boundary edge, nothing else
        assert tuple(sorted(support(a) | support(b))) in boundary
    V2 = refine.apply_positions(plan, m.V)  # (planned with smooth=False: the flat placement)
    T = plan.face_verts.reshape(-1, 3)
    area = np.linalg.norm(np.cross(V2[T[:, 1]] - V2[T[:, 0]], V2[T[:, 2]] - V2[T[:, 0]]), axis=1)
    assert area.min() > 0
    # each corner interpolated in its base face (as UVs are) lands where its vertex is
    by_corner = plan.corner_weights @ m.V[m.face_verts]
    assert np.abs(by_corner - V2[plan.face_verts]).max() < 1e-9
    return V2


def test_a_polygon_with_corners_in_line_on_two_sides_is_triangulated_without_a_flat_triangle():
    """Every fan of a triangle with points on two of its sides has a triangle with its three corners
    on one side (the root of the repeated corners: such a flat triangle, cut later, made crossings
    of one side twice)."""
    P = np.array([[0, 0, 0], [0.25, 0, 0], [0.5, 0, 0], [1, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [0, 0.5, 0.0]])
    pv = np.full((1, cutpoly.K), -1, np.int64)
    pv[0, : len(P)] = np.arange(len(P))
    tv, _, owner = cutpoly.best_fans(lambda ids: P[ids], pv, np.array([len(P)]), np.zeros((1, cutpoly.K, 4)))
    assert len(tv) == len(P) - 2 and (owner == 0).all()
    area = np.linalg.norm(np.cross(P[tv[:, 1]] - P[tv[:, 0]], P[tv[:, 2]] - P[tv[:, 0]]), axis=1) / 2
    assert area.min() > 0.01 and abs(area.sum() - 0.5) < 1e-12  # covers the triangle once


@pytest.mark.parametrize("sex,seed", [("male", 0), ("female", 3)])
def test_presets_on_the_sample_head_are_cut_without_defect_or_fallback(hm08_dir, sex, seed):
    m, surf = _head(str(hm08_dir / "head_skin.obj"))
    specs = preset_specs(m, sex, seed)
    aging = plan_wrinkle_aging(
        m.V, m.face_verts, m.face_starts, specs, surface=surf, method="aligned", smooth=False
    )
    V2 = assert_usable(m, aging)
    # measured 0.356 degrees (0.034 before the faces across a jump of the row field were left out)
    assert smallest_angle(aging.plan, V2) >= 0.2
    # measured 21,759 and 21,142 (20,716 and 20,292 before the graded transition ring, 16,174 before the rows for the shading beyond the crest); the
    # bisection adds 107,976: at most a quarter of it
    assert aging.plan.n_new_verts < 27_000


@pytest.mark.parametrize("name", DERIVED)
def test_presets_on_derived_heads_are_cut_without_defect_or_fallback(hm08_dir, name):
    m, surf = _head(str(hm08_dir / name))
    aging = plan_wrinkle_aging(
        m.V, m.face_verts, m.face_starts, preset_specs(m), surface=surf, method="aligned", smooth=False
    )
    assert_usable(m, aging)


@pytest.mark.parametrize("seed", [0, 5, 18])
def test_random_crossing_lines_of_different_widths_give_a_usable_mesh(hm08_dir, seed):
    """Twelve random lines (some at two widths) crossing and overlapping on the face; seed 0 had two
    cuts across the line slid onto one row (coinciding vertices), 5 and 18 the shortest edges."""
    m, surf = _head(str(hm08_dir / "head_skin.obj"))
    specs = stress_specs(m, seed)
    assert len(specs) >= 14
    aging = plan_wrinkle_aging(
        m.V, m.face_verts, m.face_starts, specs, surface=surf, method="aligned", smooth=False
    )
    V2 = assert_usable(m, aging)
    T = aging.plan.face_verts.reshape(-1, 3)
    shortest = np.linalg.norm(V2[T] - V2[np.roll(T, 1, axis=1)], axis=2).min()
    assert shortest > 1e-6 * surf.edge_length  # no two vertices at one place


def test_plan_of_overlapping_lines_is_deterministic(hm08_dir):
    m, surf = _head(str(hm08_dir / "head_skin.obj"))
    specs = stress_specs(m, 5, count=6)
    a = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, specs, surface=surf, method="aligned")
    b = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, specs, method="aligned")
    assert a.plan.to_dict() == b.plan.to_dict()
    assert np.array_equal(a.erosion, b.erosion)
