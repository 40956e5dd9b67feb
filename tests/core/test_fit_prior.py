"""The linear shape prior of the landmark fit (core/fit/prior): its modes and its fit.

The keys are MPFB2's twelve ethnic macro keys (young and old) on the hm08 head; the fit weighs
the young ones and one age mode made of the pairs. The hm08 derived heads in ``tests/data/hm08``
were made with the same keys, so they check the frame and units of the modes. The fit's accuracy
on remeshed heads, with the prior and without the keys of each head's ethnicity and gender
(leave one out), is measured in ``test_fit.py``.
"""

from pathlib import Path

import numpy as np
import pytest

from headaging_addon.core import landmarks as lm
from headaging_addon.core.fit import align, target
from headaging_addon.core.fit import prior as fp
from headaging_addon.core.fit.template import load_template
from headaging_addon.core.objfile import read_obj

HM08 = Path(__file__).resolve().parents[1] / "data" / "hm08"
KEYS = tuple(f"$md-${e}-${g}-${a}" for a in ("yn", "ol") for e in ("as", "ca", "af") for g in ("fe", "ma"))


def test_modes_are_the_twelve_ethnic_keys_without_their_rigid_part():
    p = fp.load_prior()
    t = load_template()
    assert p.names == KEYS and p.modes.shape == (12, t.n, 3)
    mirror = lm.mirror_vertex_map(t.V + t.offset, tol=1e-4)
    ok = mirror >= 0
    for D in p.modes:
        rms_mm = 100 * np.sqrt(np.mean(np.sum(D**2, axis=1)))
        assert 3.0 < rms_mm < 10.0  # a change of shape of a few mm, not a move of the head
        sim = align.umeyama(t.V + D, t.V)
        assert abs(sim.scale - 1) < 1e-3 and np.allclose(sim.R, np.eye(3), atol=1e-3)
        assert np.abs(sim.t).max() < 1e-3  # dm: under 0.1 mm
        # MakeHuman's macros are symmetric: mirrored vertices move mirrored (+X is lateral)
        flip = D[mirror[ok]] * [-1, 1, 1]
        assert np.abs(D[ok] - flip).max() < 1e-4


@pytest.mark.parametrize(
    "head, key", [("caucasian_male_young", 3), ("asian_male_young", 1), ("caucasian_female_old", 8)]
)
def test_a_mode_is_the_derived_head_made_with_its_key(head, key):
    """The hm08 derived head made with one key at 1.0 is the template plus that mode (after a
    similarity): the modes are in the template's frame and units."""
    t = load_template()
    H = read_obj(str(HM08 / f"head_{head}.obj")).V - t.offset
    shaped = t.V + fp.load_prior().modes[key]
    placed = align.umeyama(H, shaped).apply(H)
    assert np.abs(placed - shaped).max() < 1e-4  # dm (0.01 mm)
    other = t.V + fp.load_prior().modes[(key + 2) % 12]
    assert np.abs(align.umeyama(H, other).apply(H) - other).max() > 0.05  # another key is 5 mm off


def test_without_drops_the_named_modes_only():
    p = fp.load_prior()
    q = p.without("$md-$ca-$ma-$yn", "$md-$af-$fe-$yn")
    assert q.names == tuple(k for k in KEYS if k not in ("$md-$ca-$ma-$yn", "$md-$af-$fe-$yn"))
    assert np.array_equal(q.modes[2], p.modes[2]) and np.array_equal(q.modes[3], p.modes[5])
    with pytest.raises(KeyError, match="no prior mode"):
        p.without("$md-$ca-$ma-$old")


def test_the_age_mode_is_the_mean_change_of_the_pairs_left_outside_the_face():
    """basis(): the young keys, then ``age``, the mean old - young change over the ethnicity-gender
    pairs with both keys present, times the age weight (1 off the face, 0 on it); a pair with a
    key left out does not count, and without any pair there is no age mode."""
    p = fp.load_prior()
    t = load_template()
    names, modes, late = p.without("$md-$ca-$fe-$yn", "$md-$ca-$fe-$ol", "$md-$af-$ma-$ol").basis()
    young = [k for k in KEYS[:6] if k not in ("$md-$ca-$fe-$yn",)]
    assert names == (*young, fp.AGE) and late.tolist() == [False] * 5 + [True]
    pairs = [(k, k[:-3] + "$ol") for k in young if k not in ("$md-$af-$ma-$yn",)]
    change = np.mean([p.modes[KEYS.index(o)] - p.modes[KEYS.index(y)] for y, o in pairs], axis=0)
    assert np.allclose(modes[-1], p.age_weight[:, None] * change)
    assert np.allclose(modes[:5], [p.modes[KEYS.index(k)] for k in young])
    # the weight: 1 on the ears, 0 on the face's skin (brow, nose, lips), near 0 at the mouth corners
    w = p.age_weight
    assert all(w[t.landmarks[k]] == 1.0 for k in ("sba_l", "pa_r", "sa_l", "t_r"))
    assert all(w[t.landmarks[k]] < 1e-3 for k in ("g", "n", "prn", "ls", "sci_l", "al_r"))
    assert w[t.landmarks["ch_l"]] < 0.05
    assert fp.load_prior().without(*KEYS[6:]).basis()[0] == KEYS[:6]  # no old key: no age mode


def test_fit_recovers_the_weights_and_pose_of_a_head_made_from_the_modes():
    """The template shaped by known weights, in millimetres and turned: from the alignment,
    the prior's fit finds the weights and the similarity."""
    t = load_template()
    p = fp.load_prior().without(*KEYS[6:])  # the young keys alone: no late stage
    c = np.array([0.6, 0.0, -0.3, 0.5, 0.0, 0.25])  # any sign: the span, not only MakeHuman mixes
    a = np.radians(12.0)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    shaped = t.V + np.einsum("k,knj->nj", c, p.modes)
    V = 100.0 * shaped @ R.T + [5.0, -40.0, 12.0]
    surf = target.prepare_target(V, t.face_verts, t.face_starts)
    start = align.align(t, surf).similarity
    fit = fp.fit_prior(t, surf, start, p)
    got = np.array([fit.coefficients[k] for k in p.names])
    assert np.abs(got - c).max() < 0.05, got
    assert np.abs(fit.similarity.apply(fit.V) - V).max() < 0.5  # mm
    assert fit.score * fit.similarity.scale < 0.05  # mm
    # a start that is off by 2 cm (the alignment is often worse than the prior's fit) converges too
    off = align.Similarity(scale=start.scale, R=start.R, t=start.t + [0.0, 20.0, 0.0])
    assert np.abs(fp.fit_prior(t, surf, off, p).similarity.apply(fit.V) - V).max() < 1.0


def test_the_bare_template_gets_zero_weights():
    """On the template itself (turned, in metres) nothing in the prior fits better than none."""
    t = load_template()
    V = 0.1 * t.V @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T  # dm -> m, +Z up
    surf = target.prepare_target(V, t.face_verts, t.face_starts)
    fit = fp.fit_prior(t, surf, align.align(t, surf).similarity, fp.load_prior())
    assert max(abs(v) for v in fit.coefficients.values()) < 0.02
    assert np.abs(fit.similarity.apply(fit.V) - V).max() < 2e-4  # m


def test_the_age_mode_is_fitted_after_the_pose_and_the_ethnic_weights():
    """A head made of young keys plus the age mode: the young weights and the pose come out as
    with no age mode at all (the late stage holds them), and the age weight then brings the
    shape closer (shrunk by its ridge, so below the 0.8 it was made with)."""
    t = load_template()
    p = fp.load_prior()
    names, modes, late = p.basis()
    c = np.array([0.0, 0.4, 0.0, 0.6, 0.0, 0.0, 0.8])
    V = 100.0 * (t.V + np.einsum("k,knj->nj", c, modes)) + [5.0, -40.0, 12.0]
    surf = target.prepare_target(V, t.face_verts, t.face_starts)
    start = align.align(t, surf).similarity
    with_age = fp.fit_prior(t, surf, start, p)
    young_only = fp.fit_prior(t, surf, start, p.without(*KEYS[6:]))
    got = [with_age.coefficients[k] - young_only.coefficients[k] for k in KEYS[:6]]
    assert np.abs(got).max() < 1e-9  # the same up to rounding
    assert np.allclose(with_age.similarity.R, young_only.similarity.R, atol=1e-9)
    assert 0.1 < with_age.coefficients[fp.AGE] < 0.8
    assert with_age.score < young_only.score
