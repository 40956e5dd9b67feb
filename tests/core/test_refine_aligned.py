"""The line-aligned refinement (``method="aligned"``, core.refine.cut) on the hm08 forehead line.

One forehead line (width 0.03, depth 0.006 in hm08 decimetres: 3 mm wide, 0.6 mm deep) planned by
both methods on the sample head. The erosion the refined mesh shows is measured section by section
along the whole line (:func:`~headaging_addon.core.wrinkles.rows.cross_sections`: planes across
the line, the erosion interpolated linearly on the faces they cut).
"""

import dataclasses
import json

import numpy as np
import pytest

from headaging_addon.core import mesh as cmesh
from headaging_addon.core import surface as S
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.refine import plan as refine
from headaging_addon.core.surface import prepare_surface
from headaging_addon.core.wrinkles import erosion as E
from headaging_addon.core.wrinkles import record as rec
from headaging_addon.core.wrinkles import rows
from headaging_addon.core.wrinkles.path import wrinkle_path
from headaging_addon.core.wrinkles.plan import WrinkleSpec, displacement_normals, plan_wrinkle_aging
from headaging_addon.core.wrinkles.rows import cross_sections, cut_defect, densify, planned_path, profile_rows

FOREHEAD = [[-0.423, 7.94, 1.263], [0.0, 8.0, 1.395], [0.423, 7.94, 1.263]]
SPEC = dict(name="forehead", points=FOREHEAD, depth=0.006, width=0.03, taper=0.15)
_CACHE = {}


@pytest.fixture
def planned(hm08_dir):
    if not _CACHE:
        m = read_obj(hm08_dir / "head_skin.obj")
        surf = prepare_surface(m.V, m.face_verts, m.face_starts)
        spec = WrinkleSpec(**SPEC)
        for method in ("aligned", "bisect"):
            _CACHE[method] = plan_wrinkle_aging(
                m.V, m.face_verts, m.face_starts, [spec], surface=surf, method=method
            )
        _CACHE["aligned_flat"] = plan_wrinkle_aging(
            m.V, m.face_verts, m.face_starts, [spec], surface=surf, method="aligned", smooth=False
        )
        path = wrinkle_path(surf, points=FOREHEAD, tolerance=max(spec.width, 2 * surf.edge_length))
        _CACHE["line"] = E.Polyline(densify(surf, path, spec.width / 4).points)
        _CACHE["mesh"], _CACHE["surface"] = m, surf
    return _CACHE


def sections(aging, m, line):
    V2 = refine.apply_positions(aging.plan, m.V)
    fv2, fs2 = refine.apply_faces(aging.plan, m.face_verts, m.face_starts)
    arcs = np.linspace(0.02, 0.98, 97) * line.length  # the whole line, tapers included
    bottom, crest = cross_sections(V2, fv2, fs2, aging.erosion, line, SPEC["width"], arcs)
    expected = SPEC["depth"] * E.taper_weight(arcs, line.length, SPEC["taper"], SPEC["width"])
    return bottom / SPEC["depth"], (crest - expected) / SPEC["depth"]


@pytest.mark.parametrize("which", ["aligned", "aligned_flat"])
def test_every_cross_section_has_its_groove_on_the_line_and_its_crest_at_depth(planned, which):
    bottom, crest = sections(planned[which], planned["mesh"], planned["line"])
    assert np.isfinite(bottom).all() and np.isfinite(crest).all()
    # measured: bottom at most 1.2 % of the depth above the line, crest within 0.7 % (smooth
    # placement: the erosion is evaluated where the rows were cut, then the vertices are placed)
    assert bottom.max() <= 0.10
    assert np.abs(crest).max() <= 0.05


def test_smooth_placement_keeps_the_erosion_and_moves_the_vertices_off_the_flat_faces(planned):
    smooth, flat = planned["aligned"], planned["aligned_flat"]
    assert smooth.plan.stats["placement"] == "smooth" and flat.plan.stats["placement"] == "flat"
    assert np.array_equal(smooth.plan.face_verts, flat.plan.face_verts)
    assert np.array_equal(smooth.erosion, flat.erosion)  # evaluated at the rows' exact levels
    m = planned["mesh"]
    moved = np.linalg.norm(
        refine.apply_positions(smooth.plan, m.V) - refine.apply_positions(flat.plan, m.V), axis=1
    )
    assert moved.max() > 1e-4  # onto the smooth curves and patches (hm08 quads are about 0.05 across)
    assert moved.max() < 0.02
    assert np.allclose(np.asarray(smooth.plan.vert_weights.sum(axis=1)).ravel(), 1.0)


def test_bisection_misses_the_groove_bottom_where_the_aligned_cut_does_not(planned):
    bottom, _ = sections(planned["bisect"], planned["mesh"], planned["line"])
    finite = bottom[np.isfinite(bottom)]
    assert finite.max() > 0.10  # measured 0.5: the beads of issue 14


def test_a_quarter_of_the_vertices_or_fewer(planned):
    aligned, bisect = planned["aligned"].plan, planned["bisect"].plan
    assert aligned.n_new_verts <= 0.25 * bisect.n_new_verts  # measured 1482 against 23644
    assert aligned.stats["method"] == "aligned"


def test_refined_mesh_is_conforming_manifold_and_local(planned):
    m, plan = planned["mesh"], planned["aligned_flat"].plan
    fv2, fs2 = refine.apply_faces(plan, m.face_verts, m.face_starts)
    sizes = np.diff(fs2)
    nxt = np.arange(len(fv2)) + 1
    nxt[fs2[1:] - 1] = fs2[:-1]
    a, b = fv2, fv2[nxt]
    directed = a * (len(m.V) + plan.n_new_verts) + b
    assert len(np.unique(directed)) == len(directed)  # no edge twice in one direction
    undirected = np.minimum(a, b) * (len(m.V) + plan.n_new_verts) + np.maximum(a, b)
    _, counts = np.unique(undirected, return_counts=True)
    assert counts.max() <= 2
    # boundary edges: the base mesh's own (no T-junction leaves a hanging side)
    fvb, fsb = m.face_verts, m.face_starts
    nb = np.arange(len(fvb)) + 1
    nb[fsb[1:] - 1] = fsb[:-1]
    ub = np.minimum(fvb, fvb[nb]) * len(m.V) + np.maximum(fvb, fvb[nb])
    _, cb = np.unique(ub, return_counts=True)
    assert (counts == 1).sum() == (cb == 1).sum()
    assert sizes.min() >= 3
    # locality: every replaced face is a face around the band or one ring beyond it
    surf = planned["surface"]
    path = wrinkle_path(surf, points=FOREHEAD, tolerance=max(SPEC["width"], 2 * surf.edge_length))
    band = E.band(surf, E.Polyline(path.points), path.faces, 1.1 * SPEC["width"] + 0.12)[0]
    around = S.faces_around(surf, band)
    ring = S.faces_around(surf, np.unique(S.face_corners(surf, around)[1]))
    ring = S.faces_around(surf, np.unique(S.face_corners(surf, ring)[1]))
    # measured: within two face rings of the faces around the band (the forehead's faces are 3-5
    # widths across; the cuts across the tapers and the rows' ends reach one ring, the transition one more)
    assert np.isin(plan.removed_faces, ring).all()
    assert len(plan.removed_faces) < 3 * len(around)
    W = plan.vert_weights.tocsr()
    assert np.allclose(np.asarray(W.sum(axis=1)).ravel(), 1.0)
    assert (W.data >= 0).all()  # flat placement: every new vertex inside a face or on an edge
    cw = plan.corner_weights.tocsr()
    assert np.allclose(np.asarray(cw.sum(axis=1)).ravel(), 1.0)


def test_plan_replays_exactly_and_is_deterministic(planned, hm08_dir):
    m, aging = planned["mesh"], planned["aligned"]
    plan = aging.plan
    back = refine.RefinementPlan.from_dict(json.loads(json.dumps(plan.to_dict())))
    assert back.to_dict() == plan.to_dict()
    derived = read_obj(hm08_dir / "head_caucasian_female_old.obj")
    V2 = refine.apply_positions(back, derived.V)
    assert np.array_equal(V2[len(m.V) :], plan.vert_weights @ derived.V)
    again = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, [WrinkleSpec(**SPEC)], method="aligned")
    assert again.plan.to_dict() == plan.to_dict()
    assert np.array_equal(again.erosion, aging.erosion)


def test_smallest_angle_is_reported_and_above_the_stated_limit(planned):
    st = planned["aligned"].plan.stats
    # README: the aligned cut keeps base vertices in place, so rows passing near them make thin
    # triangles; a corner within cut.EDGE_SNAP of its longest side from a level is taken onto it:
    # measured 1.31 degrees here (0.63 without; the bisection: 21.5)
    assert st["min_angle_after_deg"] >= 1.0
    assert st["angle_bound_deg"] is None


def test_rows_follow_the_profile():
    t, snap, critical, snap0 = profile_rows("crease", 0.3, 0.0, 1.0)
    assert t[-1] == 1.0 and critical.sum() == 1 and abs(t[critical][0] - E.crest_position()) < 0.01
    x = np.linspace(0, 1, 1001)
    rows = np.concatenate([[0.0], t])
    shown = np.interp(x, rows, E.profile(rows))
    assert np.abs(shown - E.profile(x)).max() <= 0.04 + 1e-3  # ROW_TOLERANCE at resolution 1
    assert len(profile_rows("crease", 0.3, 0.0, 2.0)[0]) > len(t)
    assert (snap > 0).all() and 0 < snap0 <= 0.03


def test_unknown_method_is_refused(planned):
    m = planned["mesh"]
    with pytest.raises(Exception, match="unknown refinement method"):
        plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, [WrinkleSpec(**SPEC)], method="quadriflow")


TEN = (  # the wrinkle lines of bench/bench_apply_aging.py (forehead, glabella, crow's feet, nasolabial, neck)
    [1628, 251, 3724],
    [247, 1640, 2429],
    [959, 993, 3069],
    [1716, 245],
    [3808, 2427],
    [254, 1597],
    [2435, 3695],
    [887, 1544, 1465],
    [3003, 3645, 3568],
    [1610, 1559, 3707],
)


@pytest.mark.parametrize("width", [0.015, 0.08])
def test_many_overlapping_bands_stay_conforming(planned, width):
    """Ten wrinkles whose bands overlap (the glabella and the forehead lines, the crow's feet): every
    edge in one or two faces, the base mesh's boundary the only boundary, no face without area."""
    m, surf = planned["mesh"], planned["surface"]
    specs = [
        WrinkleSpec(name=f"w{i}", vertices=v, depth=0.002, width=width, taper=0.1) for i, v in enumerate(TEN)
    ]
    aging = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, specs, surface=surf, method="aligned")
    fv2, fs2 = refine.apply_faces(aging.plan, m.face_verts, m.face_starts)
    _, _, counts = cmesh.unique_edges(fv2, fs2)
    _, _, base = cmesh.unique_edges(m.face_verts, m.face_starts)
    assert counts.max() == 2 and (counts == 1).sum() == (base == 1).sum()
    V2 = refine.apply_positions(aging.plan, m.V)
    T = aging.plan.face_verts.reshape(-1, 3)
    area = np.linalg.norm(np.cross(V2[T[:, 1]] - V2[T[:, 0]], V2[T[:, 2]] - V2[T[:, 0]]), axis=1)
    assert area.min() > 0
    # measured: 13859 (width 0.015) and 4485 (0.08) vertices with the graded transition ring (15272
    # and 4345 before it, 10987 and 3112 before the shading rows), the bisection 325553 and 16041
    assert aging.plan.n_new_verts < (40_000 if width < 0.05 else 8_000)
    assert aging.plan.stats["min_angle_after_deg"] >= 0.2  # measured 0.305 and 0.794


def test_crossing_wrinkles_combine_by_the_larger_erosion(planned):
    m, surf = planned["mesh"], planned["surface"]
    frown = WrinkleSpec(
        name="frown", points=[[-0.05, 7.75, 1.46], [0.05, 8.1, 1.33]], depth=0.009, width=0.08, taper=0.15
    )
    specs = [WrinkleSpec(name="forehead", points=FOREHEAD, depth=0.006, width=0.08, taper=0.15), frown]
    a = plan_wrinkle_aging(
        m.V, m.face_verts, m.face_starts, specs, surface=surf, method="aligned", smooth=False
    )
    smooth = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, specs, surface=surf, method="aligned")
    assert np.array_equal(smooth.erosion, a.erosion)  # the smooth placement keeps the flat erosion
    V2 = refine.apply_positions(a.plan, m.V)
    N2 = displacement_normals(a.plan, cmesh.vertex_normals(m.V, m.face_verts, m.face_starts))
    single = [
        E.wrinkle_erosion(
            V2, N2, E.Polyline(planned_path(surf, s).points), depth=s.depth, width=s.width, taper=s.taper
        )
        for s in specs
    ]
    own = [a.erosion_of([s.name]) for s in specs]
    assert np.abs(a.erosion - np.maximum(*own)).max() <= 1e-12  # the combination rule, exactly
    for s, mine, theirs in zip(specs, own, single):
        # each wrinkle's own erosion is its function of the distance to the line, except where a row
        # was taken onto a vertex beside it (cut.EDGE_SNAP): there the row's level counts
        off = np.abs(mine - theirs) > 1e-9 * s.depth
        # measured: 1 and 23 of 306 moved vertices, by at most 5.9 % and 6.8 % of the depth
        assert off.sum() <= 0.1 * (mine != 0).sum()
        assert np.abs(mine - theirs).max() <= 0.1 * s.depth


def test_packed_record_of_an_aligned_plan_is_the_core_dict(planned):
    """A plan with fewer than 64 removed faces: the packed record writes short arrays as lists."""
    aging = planned["aligned"]
    record = aging.to_dict()
    text = rec.encode_record(rec.packed_aging_record(aging))
    assert len(record["plan"]["removed_faces"]) < 64
    assert rec.decode_record(text) == record and rec.encode_record(record) == text


def test_one_line_at_two_widths_is_cut_as_one_field(planned):
    """Young and old width of one line (as the age presets have): one line, the rows of both."""
    m, surf = planned["mesh"], planned["surface"]
    specs = [
        WrinkleSpec(name=f"w{k}", vertices=TEN[0], depth=0.001, width=0.03 * (1 + 0.4 * k), taper=0.1)
        for k in (0, 1)
    ]
    aging = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, specs, surface=surf, method="aligned")
    assert [row["refine"] for row in aging.wrinkles] == ["aligned", "aligned"]
    fv2, fs2 = refine.apply_faces(aging.plan, m.face_verts, m.face_starts)
    _, _, counts = cmesh.unique_edges(fv2, fs2)
    assert counts.max() == 2
    assert aging.plan.n_new_verts < 2500  # measured 1898 (1550 before the graded transition ring)


def _ten_at_two_widths():
    return [
        WrinkleSpec(name=f"w{i}{k}", vertices=v, depth=0.001, width=0.03 * (1 + 0.4 * k), taper=0.1)
        for i, v in enumerate(TEN)
        for k in (0, 1)
    ]


def test_overlapping_wide_bands_of_different_lines_are_cut_aligned(planned):
    """Ten lines at two widths each, bands overlapping (the forehead lines): once refused (triangles
    with a repeated corner), now cut: conforming, no defect, no note."""
    m, surf = planned["mesh"], planned["surface"]
    aging = plan_wrinkle_aging(
        m.V, m.face_verts, m.face_starts, _ten_at_two_widths(), surface=surf, method="aligned"
    )
    assert all(row["refine"] == "aligned" and not row.get("refine_note") for row in aging.wrinkles)
    assert cut_defect(aging.plan) == ""
    fv2, fs2 = refine.apply_faces(aging.plan, m.face_verts, m.face_starts)
    _, _, counts = cmesh.unique_edges(fv2, fs2)
    _, _, base = cmesh.unique_edges(m.face_verts, m.face_starts)
    assert counts.max() == 2 and (counts == 1).sum() == (base == 1).sum()
    assert aging.plan.stats["min_angle_after_deg"] >= 0.2  # measured 0.247
    assert (
        aging.plan.n_new_verts < 10_000
    )  # measured 8967 with the graded transition ring (9545 before it, 7665 before the shading rows)


def test_cut_defect_names_repeated_corners_and_doubled_edges(planned):
    plan = planned["aligned_flat"].plan
    assert cut_defect(plan) == ""
    T = plan.face_verts.reshape(-1, 3).copy()
    T[0, 1] = T[0, 0]  # a repeated corner
    T[1] = T[2]  # the same triangle twice: its three directed edges twice
    bad = dataclasses.replace(plan, face_verts=T.reshape(-1))
    assert cut_defect(bad) == "1 triangles with a repeated corner, 3 edges used twice in one direction"


def test_a_refused_aligned_cut_falls_back_to_bisection_with_a_note(planned, monkeypatch):
    """The safety net: a plan :func:`rows.cut_defect` refuses is replaced by the bisection's, and
    every wrinkle's row says so."""
    m, surf = planned["mesh"], planned["surface"]
    monkeypatch.setattr(rows, "cut_defect", lambda plan: "1 triangles with a repeated corner, 0 edges")
    specs = [WrinkleSpec(**SPEC)]
    aging = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, specs, surface=surf, method="aligned")
    assert [row["refine"] for row in aging.wrinkles] == ["bisect"]
    assert "repeated corner" in aging.wrinkles[0]["refine_note"]
    assert aging.plan.to_dict() == planned["bisect"].plan.to_dict()  # the bisection's plan exactly
