"""plan_wrinkle_aging on the hm08 head (decimetres): the crease, locality, derived heads, errors, record."""

import json

import numpy as np
import pytest

from headaging_addon.core.errors import HeadagingError, MeshError
from headaging_addon.core.mesh import vertex_normals
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.refine import plan as refine
from headaging_addon.core.surface import prepare_surface, snap_points
from headaging_addon.core.wrinkles.erosion import Polyline
from headaging_addon.core.wrinkles.path import WrinkleError, wrinkle_path
from headaging_addon.core.wrinkles.plan import (
    FoldOverError,
    WrinkleAging,
    WrinkleSpec,
    apply_aging,
    displacement_normals,
    plan_wrinkle_aging,
)

FOREHEAD = [[-0.423, 7.94, 1.263], [0.0, 8.0, 1.395], [0.423, 7.94, 1.263]]
DERIVED = [
    "head_base_neutral",
    "head_asian_male_young",
    "head_caucasian_female_old",
    "head_caucasian_female_young",
    "head_caucasian_male_old",
    "head_caucasian_male_young",
]
WIDTH, DEPTH = 0.08, 0.006  # 8 mm and 0.6 mm in the OBJ's decimetres


def spec(**kw):
    d = dict(name="forehead", points=FOREHEAD, depth=DEPTH, width=WIDTH, taper=0.15)
    d.update(kw)
    return WrinkleSpec(**d)


_CACHE = {}


@pytest.fixture
def base(hm08_dir):
    if "base" not in _CACHE:
        m = read_obj(hm08_dir / "head_skin.obj")
        surf = prepare_surface(m.V, m.face_verts, m.face_starts)
        aging = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, [spec()], surface=surf)
        _CACHE["base"] = m, surf, aging
    return _CACHE["base"]


def middle_section(aging, V2, line, half=0.25):
    """Refined vertices within ``half * WIDTH`` (along the line) of the line's middle."""
    d, _, arc, _ = line.closest(V2)
    near = (np.abs(arc - line.length / 2) < half * WIDTH) & (d < WIDTH)
    return near, d


def test_crease_rises_by_depth_beside_a_line_that_stays(base):
    m, surf, aging = base
    V2 = refine.apply_positions(aging.plan, m.V)
    fv2, fs2 = refine.apply_faces(aging.plan, m.face_verts, m.face_starts)
    aged, _, _ = apply_aging(aging, m.V, m.face_verts, m.face_starts)
    flat = prepare_surface(V2, fv2, fs2)
    height = snap_points(flat, aged)[2]  # distance of every aged vertex from the unaged surface
    line = Polyline(wrinkle_path(surf, points=FOREHEAD).points)
    near, d = middle_section(aging, V2, line)
    assert near.sum() > 15
    crest = height[near].max()
    assert abs(crest - DEPTH) <= 0.1 * DEPTH
    # the vertices on the line (within 3 % of the width, along its middle half) stay down
    _, _, arc, _ = line.closest(V2)
    on_line = (d < 0.03 * WIDTH) & (np.abs(arc - line.length / 2) < line.length / 4)
    assert on_line.sum() >= 3
    assert height[on_line].max() <= 0.1 * DEPTH
    # both sides rise (a groove between two shoulders, not a step)
    _, foot, _, tangent = line.closest(V2)
    side = np.einsum("ij,ij->i", np.cross(flat.normals, tangent), V2 - foot) > 0
    for s in (side, ~side):  # each side sampled by its own vertices (edges of 0.2 width there)
        assert height[near & s].max() > 0.8 * DEPTH
    w = aging.wrinkles[0]
    assert w["max_displacement"] == pytest.approx(aging.erosion.max())
    assert w["vertices_added"] == aging.plan.n_new_verts > 0


def test_vertices_outside_the_band_do_not_move_at_all(base):
    m, surf, aging = base
    aged, _, _ = apply_aging(aging, m.V, m.face_verts, m.face_starts)
    n = len(m.V)
    moved = np.flatnonzero(np.any(aged[:n] != m.V, axis=1))
    assert 0 < len(moved) <= aging.wrinkles[0]["band_vertices"]
    line = Polyline(wrinkle_path(surf, points=FOREHEAD).points)
    far = line.closest(m.V)[0] >= WIDTH
    assert far.sum() > 4000
    assert aged[:n][far].tobytes() == m.V[far].tobytes()  # bitwise
    assert np.all(aging.erosion[:n][far] == 0.0)


def test_refinement_only_near_the_line(base):
    m, surf, aging = base
    V2 = refine.apply_positions(aging.plan, m.V)
    line = Polyline(wrinkle_path(surf, points=FOREHEAD).points)
    d = line.closest(V2[len(m.V) :])[0]
    longest = np.linalg.norm(np.diff(m.V[m.face_verts], axis=0), axis=1).max()
    assert d.max() < 1.1 * WIDTH + 2 * longest
    assert aging.plan.n_base_verts == len(m.V)


@pytest.mark.parametrize("name", DERIVED)
def test_derived_heads_get_the_same_depth_along_their_own_normals(base, hm08_dir, name):
    m, surf, aging = base
    path = hm08_dir / f"{name}.obj"
    if not path.exists():
        pytest.skip(f"{path} is absent")
    d = read_obj(path)
    assert np.array_equal(d.face_verts, m.face_verts)
    aged, fv2, fs2 = apply_aging(aging, d.V, d.face_verts, d.face_starts)
    V2 = refine.apply_positions(aging.plan, d.V)
    N2 = displacement_normals(aging.plan, vertex_normals(d.V, d.face_verts, d.face_starts))
    rise = np.einsum("ij,ij->i", aged - V2, N2)
    assert np.allclose(np.cross(aged - V2, N2), 0.0, atol=1e-12)  # along the derived head's normals
    # the middle of the derived head's own line (its control points follow its vertices)
    base_near = middle_section(
        aging, refine.apply_positions(aging.plan, m.V), Polyline(wrinkle_path(surf, points=FOREHEAD).points)
    )[0]
    assert abs(rise[base_near].max() - DEPTH) <= 0.1 * DEPTH
    assert (
        np.any(aged[: len(d.V)] != d.V)
        and aged[: len(d.V)][aging.erosion[: len(d.V)] == 0].tobytes()
        == d.V[aging.erosion[: len(d.V)] == 0].tobytes()
    )


def test_record_round_trip_is_exact(base):
    m, surf, aging = base
    d = aging.to_dict()
    back = WrinkleAging.from_dict(json.loads(json.dumps(d)))
    assert back.erosion.tobytes() == aging.erosion.tobytes()
    assert back.to_dict() == d
    assert back.specs[0]["points"] == FOREHEAD and back.wrinkles == aging.wrinkles
    with pytest.raises(HeadagingError, match="erosion does not match"):
        WrinkleAging.from_dict({**d, "erosion": {**d["erosion"], "size": 3}})
    with pytest.raises(HeadagingError, match="not a wrinkle aging record"):
        WrinkleAging.from_dict({"format": "other"})


def test_spec_round_trip_and_disabled_wrinkles(base):
    m, surf, _ = base
    s = spec(asymmetry=0.3)
    assert WrinkleSpec.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    off = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, [spec(enabled=False)], surface=surf)
    assert (
        off.plan.is_empty
        and not off.erosion.any()
        and off.wrinkles == [{"name": "forehead", "enabled": False}]
    )


def test_two_wrinkles_never_overshoot(base):
    m, surf, _ = base
    lower = [[-0.35, 7.85, 1.33], [0.35, 7.85, 1.33]]
    a = plan_wrinkle_aging(
        m.V,
        m.face_verts,
        m.face_starts,
        [spec(), spec(name="lower", points=lower, depth=2 * DEPTH)],
        surface=surf,
        refine=False,
    )
    assert 0 < a.erosion.max() <= 2 * DEPTH
    assert [w["name"] for w in a.wrinkles] == ["forehead", "lower"]


def test_per_wrinkle_refine_time_is_its_share_of_the_one_joint_plan(base):
    m, surf, _ = base
    lower = [[-0.35, 7.85, 1.33], [0.35, 7.85, 1.33]]
    a = plan_wrinkle_aging(
        m.V,
        m.face_verts,
        m.face_starts,
        [spec(), spec(name="lower", points=lower, width=0.5 * WIDTH)],
        surface=surf,
    )
    rows = a.wrinkles
    assert [list(w["seconds"]) for w in rows] == [["path", "band", "refine", "factors", "fold_check"]] * 2
    shares = [w["seconds"]["refine"] for w in rows]
    assert sum(shares) == pytest.approx(a.seconds["refine"], rel=1e-9)  # not the joint time once per wrinkle
    assert sum(w["vertices_added"] for w in rows) == a.plan.n_new_verts
    big = int(np.argmax([w["vertices_added"] for w in rows]))
    assert shares[big] == max(shares) and 0 < min(shares) < a.seconds["refine"]


def test_no_refinement_keeps_the_mesh(base):
    m, surf, _ = base
    a = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, [spec()], surface=surf, refine=False)
    assert a.plan.is_empty and len(a.erosion) == len(m.V) and a.erosion.max() > 0


def _copy(m):
    return m.V.copy(), m.face_verts.copy(), m.face_starts.copy()


def _band_vertex(m):
    return int(np.argmin(np.linalg.norm(m.V - np.array(FOREHEAD[1]), axis=1)))


def _with_ngon(m):
    """Merge two quads at the forehead into a hexagon."""
    V, fv, fs = _copy(m)
    v = _band_vertex(m)
    faces = [f for f in range(len(fs) - 1) if v in fv[fs[f] : fs[f + 1]]][:2]
    q1, q2 = (list(fv[fs[f] : fs[f + 1]]) for f in faces)
    shared = [x for x in q1 if x in q2]
    a, b = shared
    if q1[(q1.index(a) + 1) % 4] != b:
        a, b = b, a
    i, j = q1.index(b), q2.index(a)
    hexagon = [q1[(i + k) % 4] for k in range(4)] + [q2[(j + k) % 4] for k in range(1, 3)]
    keep = [list(fv[fs[f] : fs[f + 1]]) for f in range(len(fs) - 1) if f not in faces] + [hexagon]
    from headaging_addon.core.mesh import faces_from_lists

    return (V, *faces_from_lists(keep))


def _with_degenerate(m):
    """Add a zero-area triangle (three collinear corners) on an edge at the forehead."""
    V, fv, fs = _copy(m)
    v = _band_vertex(m)
    f = next(f for f in range(len(fs) - 1) if v in fv[fs[f] : fs[f + 1]])
    q = fv[fs[f] : fs[f + 1]]
    V = np.concatenate([V, [(V[q[0]] + V[q[1]]) / 2]])
    fv = np.concatenate([fv, [q[1], q[0], len(V) - 1]])
    fs = np.concatenate([fs, [len(fv)]])
    return V, fv, fs


def _with_nonmanifold(m):
    V, fv, fs = _copy(m)
    v = _band_vertex(m)
    f = next(f for f in range(len(fs) - 1) if v in fv[fs[f] : fs[f + 1]])
    q = fv[fs[f] : fs[f + 1]]
    new = len(V)
    V = np.concatenate([V, [V[q[0]] + [0.0, 0.0, 0.05]]])
    fv = np.concatenate([fv, [q[1], q[0], new]])
    fs = np.concatenate([fs, [len(fv)]])
    return V, fv, fs


def _with_flipped(m):
    """Reverse the corner order of one face at the forehead (its normal points inwards)."""
    V, fv, fs = _copy(m)
    v = _band_vertex(m)
    f = next(f for f in range(len(fs) - 1) if v in fv[fs[f] : fs[f + 1]])
    fv[fs[f] : fs[f + 1]] = fv[fs[f] : fs[f + 1]][::-1].copy()
    return V, fv, fs


@pytest.mark.parametrize(
    "make, kw, error, words",
    [
        (None, {"points": FOREHEAD[:1]}, WrinkleError, "at least 2 control points"),
        (None, {"points": [FOREHEAD[0], FOREHEAD[0]]}, WrinkleError, "coincide"),
        (None, {"points": [FOREHEAD[0], [0.0, 8.0, 2.4]]}, WrinkleError, "off the surface"),
        (None, {"width": 0.0}, WrinkleError, "width must be greater than 0"),
        (None, {"width": -0.01}, WrinkleError, "width must be greater than 0"),
        (None, {"depth": -0.01}, WrinkleError, "depth must be 0 or more"),
        (None, {"depth": 3 * WIDTH}, FoldOverError, "largest safe depth"),
        (None, {"profile": "zigzag"}, WrinkleError, "profile must be one of"),
        (None, {"groove": 0.0}, WrinkleError, "groove"),
        (None, {"asymmetry": 2.0}, WrinkleError, "asymmetry"),
        (None, {"width": float("nan")}, WrinkleError, "finite"),
        (_with_ngon, {}, MeshError, "corners"),
        (_with_degenerate, {}, MeshError, "degenerate"),
        (_with_nonmanifold, {}, MeshError, "more than two faces .non-manifold"),
        (_with_flipped, {}, MeshError, "oriented inconsistently"),
    ],
)
def test_bad_input_is_refused_by_name_and_nothing_changes(base, make, kw, error, words):
    m = base[0]
    V, fv, fs = make(m) if make else _copy(m)
    before = V.tobytes(), fv.tobytes(), fs.tobytes()
    with pytest.raises(error, match=words) as info:
        plan_wrinkle_aging(V, fv, fs, [spec(**kw)])
    assert "forehead" in str(info.value) or "width" in str(info.value)
    assert (V.tobytes(), fv.tobytes(), fs.tobytes()) == before


def test_points_on_different_parts_are_refused(base):
    m = base[0]
    n = len(m.V)
    V = np.concatenate([m.V, m.V + [5.0, 0.0, 0.0]])
    fv = np.concatenate([m.face_verts, m.face_verts + n])
    fs = np.concatenate([m.face_starts, m.face_starts[1:] + len(m.face_verts)])
    with pytest.raises(WrinkleError, match="forehead.*different connected parts"):
        plan_wrinkle_aging(V, fv, fs, [spec(points=[FOREHEAD[0], np.add(FOREHEAD[2], [5.0, 0, 0]).tolist()])])


def test_duplicate_names_are_refused(base):
    m, surf, _ = base
    with pytest.raises(WrinkleError, match="named 'forehead'"):
        plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, [spec(), spec()], surface=surf)


def test_progress_is_reported(base):
    m, surf, _ = base
    seen = []
    plan_wrinkle_aging(
        m.V,
        m.face_verts,
        m.face_starts,
        [spec()],
        surface=surf,
        refine=False,
        progress=lambda f, msg: seen.append((f, msg)),
    )
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and len(seen) >= 3


@pytest.mark.parametrize("method", ["aligned", "bisect"])
def test_crossing_wrinkles_combine_by_the_larger_displacement_everywhere(base, method):
    """Refined and crossing: every refined vertex gets the larger of the two single erosions (at the
    positions the erosion is evaluated at: flat ones for the aligned cut, so placed flat here)."""
    from headaging_addon.core.wrinkles.erosion import wrinkle_erosion

    m, surf, _ = base
    frown = spec(name="frown", points=[[-0.05, 7.75, 1.46], [0.05, 8.1, 1.33]], depth=1.5 * DEPTH)
    specs = [spec(), frown]
    smooth = method == "bisect"
    a = plan_wrinkle_aging(
        m.V, m.face_verts, m.face_starts, specs, surface=surf, method=method, smooth=smooth
    )
    V2 = refine.apply_positions(a.plan, m.V)
    N2 = displacement_normals(a.plan, vertex_normals(m.V, m.face_verts, m.face_starts))
    single = [
        wrinkle_erosion(
            V2,
            N2,
            Polyline(wrinkle_path(surf, points=s.points).points),
            depth=s.depth,
            width=s.width,
            taper=s.taper,
        )
        for s in specs
    ]
    expect = np.maximum(*single)
    miss = np.abs(a.erosion - expect)
    if method == "bisect":
        assert miss.max() <= 1e-9 * DEPTH
    else:  # a vertex on a row has the row's distance (where the cut's root or snap put it)
        moved = (a.erosion > 0) | (expect > 0)
        assert moved.sum() > 300
        assert np.median(miss[moved]) <= 1e-3 * DEPTH
        assert np.percentile(miss[moved], 90) <= 0.02 * DEPTH
        assert miss.max() <= 0.08 * 1.5 * DEPTH
    assert a.erosion.max() <= 1.5 * DEPTH * (1 + 1e-12)
    assert sum(w["vertices_added"] for w in a.wrinkles) == a.plan.n_new_verts


def test_moved_lists_exactly_the_displaced_vertices(base):
    _, _, aging = base
    assert np.array_equal(aging.moved, np.flatnonzero(aging.erosion))


@pytest.mark.parametrize(
    "name, vertices, depth, width",
    [
        ("under_eye", [2245, 2274, 3382], 0.0033, 0.025),  # across the lower eyelid's quickly turning normals
        ("neck", [769, 797, 795, 2922, 2900], 0.0063, 0.04),
    ],
)
def test_modest_depths_on_curved_skin_are_not_refused(base, name, vertices, depth, width):
    """Regression: displacing along the refined mesh's flat-facet normals folded tiny faces here."""
    m, surf, _ = base
    s = WrinkleSpec(name=name, vertices=vertices, depth=depth, width=width, taper=0.1)
    a = plan_wrinkle_aging(m.V, m.face_verts, m.face_starts, [s], surface=surf)
    assert a.erosion.max() == pytest.approx(depth, rel=0.1)


def test_displacement_normals_are_unit_and_keep_the_base_rows(base):
    m, _, aging = base
    N = vertex_normals(m.V, m.face_verts, m.face_starts)
    D = displacement_normals(aging.plan, N)
    assert D.shape == (len(m.V) + aging.plan.n_new_verts, 3)
    assert D[: len(m.V)].tobytes() == N.tobytes()
    np.testing.assert_allclose(np.linalg.norm(D[len(m.V) :], axis=1), 1.0, atol=1e-12)


def test_erosion_of_a_subset_uses_the_same_rule_on_the_same_plan(base):
    """Per-group shape keys come from erosion_of: it must equal a separate plan of that subset."""
    m, surf, _ = base
    lower = [[-0.35, 7.85, 1.33], [0.35, 7.85, 1.33]]
    both = plan_wrinkle_aging(
        m.V,
        m.face_verts,
        m.face_starts,
        [spec(), spec(name="lower", points=lower, depth=2 * DEPTH)],
        surface=surf,
    )
    assert np.array_equal(both.erosion_of(["forehead", "lower"]), both.erosion)
    only_lower = both.erosion_of(["lower"])
    alone = plan_wrinkle_aging(
        m.V,
        m.face_verts,
        m.face_starts,
        [spec(depth=0.0), spec(name="lower", points=lower, depth=2 * DEPTH)],
        surface=surf,
    )
    assert alone.plan.n_new_verts == both.plan.n_new_verts
    assert np.allclose(only_lower, alone.erosion, atol=1e-12)
    assert np.all(only_lower <= both.erosion + 1e-15) and only_lower.max() > 0
    with pytest.raises(HeadagingError, match="no erosion kept"):
        both.erosion_of(["nope"])
