"""The landmark fit (core/fit): template, alignment, non-rigid ICP, transfer, bad input.

Accuracy is measured on hm08 derived heads given another topology (``tests/data``, made by
``tools/make_fit_test_heads.py``: decimated triangles, metres, +Z up, turned by a few degrees)
against the positions of the hm08 landmark vertices on those heads.

The fit's shape prior (core/fit/prior) is made of MPFB2's twelve ethnic macro keys (young and
old), the same MakeHuman keys that made the test heads (each head is Basis plus one key): with
the whole prior the young heads are in its span and the old ones nearly (a circular check). So
every head is also fitted with the prior *without* both keys of its ethnicity and gender
(:data:`LEAVE_OUT`, leave one out: young and old, so the age mode is made of the other pairs
only) and without any prior.
"""

from pathlib import Path

import numpy as np
import pytest

from headaging_addon.core import landmarks as lm
from headaging_addon.core import mesh
from headaging_addon.core.errors import HeadagingError
from headaging_addon.core.fit import FitError, align, fit_landmarks, nicp, pipeline, target, units
from headaging_addon.core.fit.prior import AGE, load_prior
from headaging_addon.core.fit.template import load_template

DATA = Path(__file__).resolve().parents[1] / "data"
#: the fit was developed on the first three; male_young was added afterwards as a held-out check,
#: female_old with the shape prior
HEADS = ("female_young", "male_old", "asian_male", "male_young", "female_old")
#: the prior's keys with each head's ethnicity and gender (young first, then old)
LEAVE_OUT = {
    "female_young": ("$md-$ca-$fe-$yn", "$md-$ca-$fe-$ol"),
    "male_old": ("$md-$ca-$ma-$yn", "$md-$ca-$ma-$ol"),
    "asian_male": ("$md-$as-$ma-$yn", "$md-$as-$ma-$ol"),
    "male_young": ("$md-$ca-$ma-$yn", "$md-$ca-$ma-$ol"),
    "female_old": ("$md-$ca-$fe-$yn", "$md-$ca-$fe-$ol"),
}
OLD = ("male_old", "female_old")


def load_head(name):
    d = np.load(DATA / f"fit_head_{name}.npz")
    fv, fs = mesh.faces_from_array(d["F"])
    truth = dict(zip(d["landmark_names"].tolist(), d["landmark_positions"]))
    return d["V"].astype(np.float64), fv, fs, truth


def rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.radians(degrees)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _fit_all(prior_for):
    out = {}
    for name in HEADS:
        V, fv, fs, truth = load_head(name)
        out[name] = (fit_landmarks(V, fv, fs, prior=prior_for(name)), V, truth)
    return out


@pytest.fixture(scope="module")
def fits():
    """One fit per test head, with the shipped prior (they take a few seconds each)."""
    return _fit_all(lambda name: True)


@pytest.fixture(scope="module")
def fits_leave_one_out():
    return _fit_all(lambda name: load_prior().without(*LEAVE_OUT[name]))


@pytest.fixture(scope="module")
def fits_without_prior():
    return _fit_all(lambda name: False)


def worst_mm(fits, name):
    result, _, truth = fits[name]
    return max(errors_mm(result, truth).values())


def errors_mm(result, truth):
    return {
        k: 1000.0 * float(np.linalg.norm(np.array(v["position"]) - truth[k]))
        for k, v in result.landmarks.items()
    }


def test_template_is_the_hm08_head():
    t = load_template()
    assert t.n == lm.hm08_vertex_count() and set(t.landmarks) == set(lm.NAMES)
    assert np.allclose((t.V.min(axis=0) + t.V.max(axis=0)) / 2, 0)  # centred
    assert t.boundary.sum() == 46  # the neck cut
    # pockets (eye sockets, mouth) are left out of the data term, symmetric left/right
    mirror = lm.mirror_vertex_map(t.V + t.offset, tol=1e-4)
    ok = mirror >= 0
    assert np.array_equal(t.weights[ok], t.weights[mirror[ok]])
    assert 0.1 < 1 - t.weights.mean() < 0.3
    assert all(t.weights[t.landmarks[k]] == 1 for k in ("prn", "n", "g", "t_l", "zy_r", "gn"))


def test_alignment_recovers_pose_and_scale_from_the_head_alone():
    """The template itself, turned by 130 degrees about a skew axis, in millimetres: the
    alignment (no seeds) must find that similarity."""
    t = load_template()
    R = rotation([0.3, 1.0, -0.5], 130.0)
    V = 100.0 * t.V @ R.T + np.array([40.0, -700.0, 25.0])  # dm -> mm
    surf = target.prepare_target(V, t.face_verts, t.face_starts)
    sim = align.align(t, surf).similarity
    assert sim.scale == pytest.approx(100.0, rel=0.01)
    angle = np.degrees(np.arccos(np.clip((np.trace(sim.R @ R.T) - 1) / 2, -1, 1)))
    assert angle < 1.0
    assert np.abs(sim.apply(t.V) - V).max() < 1.5  # mm


def test_umeyama_is_exact_on_noise_free_points():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(30, 3))
    R = rotation([1, 2, 3], 77)
    sim = align.umeyama(X, 2.5 * X @ R.T + [1, 2, 3])
    assert sim.scale == pytest.approx(2.5) and np.allclose(sim.R, R) and np.allclose(sim.t, [1, 2, 3])


@pytest.mark.parametrize("name", HEADS)
def test_remeshed_heads_landmark_median_error(fits, name):
    """Median landmark error <= 2 mm on every remeshed head (issue 12)."""
    result, V, truth = fits[name]
    err = errors_mm(result, truth)
    assert set(err) == set(lm.NAMES)
    assert np.median(list(err.values())) <= 2.0, sorted(err.items(), key=lambda kv: -kv[1])[:5]


@pytest.mark.parametrize("name", HEADS)
def test_leave_one_out_landmark_median_error(fits_leave_one_out, name):
    """Median <= 2 mm also with the prior that lacks the head's own keys."""
    result, _, truth = fits_leave_one_out[name]
    assert np.median(list(errors_mm(result, truth).values())) <= 2.0


@pytest.mark.parametrize("name", HEADS)
def test_prior_never_makes_the_worst_error_worse(fits, fits_leave_one_out, fits_without_prior, name):
    """Measured without the prior: worst 6.9-10.8 mm. With it, also leaving the head's own key
    out, no head's worst landmark is farther off."""
    without = worst_mm(fits_without_prior, name)
    assert without > 5.0  # the problem the prior is for
    assert worst_mm(fits, name) <= without and worst_mm(fits_leave_one_out, name) <= without


@pytest.mark.parametrize("name", ["female_young", "asian_male", "male_young"])
def test_prior_weights_find_the_key_that_made_a_young_head(fits, name):
    """Each young head is Basis plus one young key at 1.0: the fitted weights say which (report),
    and the age mode (fitted after them, on what they leave) stays near 0."""
    rep = fits[name][0].report["prior"]
    assert rep["used"]
    weights = rep["coefficients"]
    own = LEAVE_OUT[name][0]
    assert weights[own] == pytest.approx(1.0, abs=0.1)
    assert all(abs(v) < 0.15 for k, v in weights.items() if k != own)
    assert abs(weights[AGE]) < 0.02


def test_age_weight_tells_the_old_heads_from_the_young(fits):
    """The age mode's weight is near 0 on the young heads and clearly above on the old ones
    (measured with the shipped prior: young 0.00, old 0.15 and 0.16; leaving out each head's
    ethnicity and gender: young -0.02 to 0.08, old 0.10 and 0.14)."""
    age = {name: fits[name][0].report["prior"]["coefficients"][AGE] for name in HEADS}
    assert max(abs(v) for name, v in age.items() if name not in OLD) < 0.02
    assert min(age[name] for name in OLD) > 0.1


def test_worst_error_with_the_shipped_prior(fits):
    """Worst <= 5 mm with the shipped prior on every head. Circular (each head's own key is in the
    prior, and the age mode is made partly of its pair); the honest check of issue 12's target
    is the leave-one-out test below."""
    assert max(worst_mm(fits, name) for name in HEADS) <= 5.0


def test_remeshed_heads_landmark_worst_error_leave_one_out(fits_leave_one_out):
    """Issue 12's target, worst <= 5 mm on every head, with the prior that lacks the head's own
    keys. Measured median / worst mm: female_young 0.80 / 4.65 (g), male_old 0.77 / 4.20 (go),
    asian_male 0.97 / 4.40 (tr), male_young 0.46 / 2.62 (g), female_old 0.69 / 4.42 (g). The
    same heads sampled otherwise do not all hold it (test_fit_sampling.py)."""
    assert max(worst_mm(fits_leave_one_out, name) for name in HEADS) <= 5.0


def _leave_one_out_without(name, monkeypatch, **settings):
    """The leave-one-out fit of head ``name`` with pipeline settings changed; errors (mm)."""
    for key, value in settings.items():
        monkeypatch.setattr(pipeline, key, value)
    V, fv, fs, truth = load_head(name)
    return errors_mm(fit_landmarks(V, fv, fs, prior=load_prior().without(*LEAVE_OUT[name])), truth)


def test_pulling_along_the_ears_places_the_ear_landmarks(fits_leave_one_out, monkeypatch):
    """With the prior the NICP pulls across the skin only, except in the ears and lips, whose folds
    say where a vertex belongs along the skin. Without that (no feature masks), female_old's ear
    lobes land farther off (measured sba 4.8 -> 7.1 mm)."""
    ears = ("sba_l", "sba_r", "sa_l", "sa_r", "pa_l", "pa_r")
    err = errors_mm(fits_leave_one_out["female_old"][0], fits_leave_one_out["female_old"][2])
    without = _leave_one_out_without("female_old", monkeypatch, FEATURE_MASKS=())
    assert max(err[k] for k in ears) + 1.0 < max(without[k] for k in ears)


def test_the_lips_stiffness_holds_the_mouth_corners(fits_leave_one_out, monkeypatch):
    """The schedule's last, low stiffness would let the lip margins slide and the mouth corners
    (in the mouth pocket, no data) with them: measured on asian_male, ch 4.9 -> 5.4 mm without
    the lips' own stiffness."""
    err = errors_mm(fits_leave_one_out["asian_male"][0], fits_leave_one_out["asian_male"][2])
    without = _leave_one_out_without("asian_male", monkeypatch, LIPS_STIFFNESS=0.0)
    assert max(err["ch_l"], err["ch_r"]) + 0.2 < min(without["ch_l"], without["ch_r"])


def test_landmarks_lie_on_the_surface_at_their_vertex(fits):
    result, V, _ = fits["female_young"]
    P = np.array([v["position"] for v in result.landmarks.values()])
    idx = np.array([v["vertex"] for v in result.landmarks.values()])
    near = lm.nearest_vertices(V, P)
    assert np.array_equal(near, idx)  # the vertex is the one nearest the surface point
    assert np.all(np.linalg.norm(V[idx] - P, axis=1) < 0.01)  # within a cm: a vertex of that face
    assert units(result.metres_per_unit)["name"] == "m"
    assert all(v["residual"] >= 0 for v in result.landmarks.values())


def test_fit_follows_the_input_units_and_pose(fits):
    """The same head in millimetres and turned by 90 degrees: landmarks follow the transform."""
    result_m, V, _ = fits["male_old"]
    R = rotation([1, 0, 0], 90)
    _, fv, fs, _ = load_head("male_old")
    result = fit_landmarks(1000.0 * V @ R.T, fv, fs)
    assert units(result.metres_per_unit)["name"] == "mm"
    P_m = np.array([result_m.landmarks[k]["position"] for k in lm.NAMES])
    P = np.array([result.landmarks[k]["position"] for k in lm.NAMES])
    moved = np.linalg.norm(P @ R - 1000.0 * P_m, axis=1)  # mm
    assert np.median(moved) < 1.0 and moved.max() < 5.0


def test_seeds_guide_the_fit():
    V, fv, fs, truth = load_head("male_old")
    seeds = {k: truth[k] for k in ("prn", "en_l", "en_r", "ch_l", "ch_r")}
    result = fit_landmarks(V, fv, fs, seeds=seeds)
    err = errors_mm(result, truth)
    assert max(err[k] for k in ("prn", "en_l", "en_r")) < 2.0
    with pytest.raises(HeadagingError, match="unknown seed landmark"):
        fit_landmarks(V, fv, fs, seeds={"nose": truth["prn"]})


def _grid_box(n=12):
    """A closed cube of quads (n x n per side), 1 unit wide."""
    faces, verts, index = [], [], {}

    def vid(p):
        key = tuple(np.round(p, 9))
        if key not in index:
            index[key] = len(verts)
            verts.append(p)
        return index[key]

    s = np.linspace(-0.5, 0.5, n + 1)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            for i in range(n):
                for j in range(n):
                    quad = []
                    for a, b in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                        p = np.zeros(3)
                        p[axis] = 0.5 * sign
                        p[(axis + 1) % 3], p[(axis + 2) % 3] = s[a], s[b]
                        quad.append(vid(p))
                    faces.append(quad if sign > 0 else quad[::-1])
    fv, fs = mesh.faces_from_lists(faces)
    return np.array(verts), fv, fs


def _torus(n=48, m=24, R=1.0, r=0.35):
    u, v = np.meshgrid(
        np.linspace(0, 2 * np.pi, n, endpoint=False), np.linspace(0, 2 * np.pi, m, endpoint=False)
    )
    V = np.stack(
        [(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], -1
    ).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(m))
    a = j * n + i
    b = j * n + (i + 1) % n
    c = ((j + 1) % m) * n + (i + 1) % n
    d = ((j + 1) % m) * n + i
    return V, *mesh.faces_from_array(np.stack([a, b, c, d], -1).reshape(-1, 4))


@pytest.mark.parametrize("shape", ["cube", "torus"])
def test_a_shape_that_is_not_a_head_is_refused(shape):
    V, fv, fs = _grid_box() if shape == "cube" else _torus()
    with pytest.raises(FitError, match="does not look like a head") as info:
        fit_landmarks(0.25 * V, fv, fs)
    rep = info.value.report
    assert rep["rigid"]["trimmed_distance_mm"] > 6.0 or rep["face_coverage"] < 0.3


def test_a_point_cloud_is_refused():
    V, _, _, _ = load_head("male_old")
    with pytest.raises(HeadagingError, match="no faces: a point cloud"):
        fit_landmarks(V, np.zeros(0, np.int64), np.zeros(1, np.int64))


def test_a_head_without_its_face_is_refused():
    V, fv, fs, truth = load_head("female_young")
    F = fv.reshape(-1, 3)
    ahead = truth["prn"] - 0.5 * (truth["t_l"] + truth["t_r"])  # the face's direction
    ahead /= np.linalg.norm(ahead)
    centre = 0.5 * (truth["t_l"] + truth["t_r"])
    keep = ((V[F].mean(axis=1) - centre) @ ahead) < 0.04  # cut everything 4 cm in front of the ears
    with pytest.raises(FitError, match="large part of the head is missing|does not look like a head"):
        fit_landmarks(V, *mesh.faces_from_array(F[keep]))


def test_missing_ear_names_its_landmarks_instead_of_placing_them():
    V, fv, fs, truth = load_head("female_young")
    F = fv.reshape(-1, 3)
    ear = truth["pra_l"]
    keep = np.linalg.norm(V[F].mean(axis=1) - ear, axis=1) > 0.035  # no left ear
    with pytest.raises(FitError, match="uncertain") as info:
        fit_landmarks(V, *mesh.faces_from_array(F[keep]))
    named = set(info.value.report["uncertain"])
    assert named and named <= {"sa_l", "sba_l", "pra_l", "pa_l", "t_l", "zy_l", "go_l"}
    assert "landmarks" in info.value.report  # where they would have gone, for the report only


def test_stiffness_schedule_beats_one_low_stiffness():
    """Coarse-to-fine matters: the schedule's last stiffness alone, from the rigid start, lands
    the landmarks worse than the whole schedule (median over the landmarks)."""
    V, fv, fs, truth = load_head("asian_male")
    t = load_template()
    surf = target.prepare_target(V, fv, fs)
    sim = align.align(t, surf).similarity
    local = surf.transformed(1 / sim.scale, sim.R.T, -sim.R.T @ sim.t / sim.scale)
    names, idx = t.landmark_indices()
    T = np.array([truth[k] for k in names])

    def median_mm(schedule):
        res = nicp.register(t, local, schedule=schedule)
        return 1000 * np.median(np.linalg.norm(sim.apply(res.V[idx]) - T, axis=1))

    assert median_mm(nicp.SCHEDULE) < median_mm(nicp.SCHEDULE[-1:])
