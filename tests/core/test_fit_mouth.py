"""The landmark fit's mouth weights and fixed iteration count (core/fit/pipeline, core/fit/nicp).

With the prior, the lips' data weight reaches only :data:`pipeline.MOUTH_RINGS` edge ring into
the mouth pocket (3 elsewhere): deeper lip-margin vertices paired with the walls of the head's
own mouth pocket and pulled the mouth corners back into it, the more so the finer the head was
sampled (asian_male at decimation 0.5: ch 6.1 mm). Every NICP stage runs its
:data:`pipeline.PRIOR_ITERATIONS`, so the ears' result does not hang on where a change elsewhere
happened to end a stage (the first three stop once settled). Heads from ``tests/data`` (see test_fit.py), fitted leave one out.
"""

import numpy as np
import pytest

from headaging_addon.core import landmarks as lm
from headaging_addon.core.fit import fit_landmarks, pipeline
from headaging_addon.core.fit.prior import load_prior
from headaging_addon.core.fit.template import load_template

from .test_fit import errors_mm, load_head

ASIAN_MALE = "$md-$as-$ma-$yn"
FEMALE = "$md-$ca-$fe-$yn"
EARS = ("sba_l", "sba_r", "sa_l", "sa_r", "pa_l", "pa_r", "pra_l", "pra_r", "t_l", "t_r")


def _fit(name, key, monkeypatch=None, rings=None):
    """The leave-one-out fit of ``name`` (result, errors mm), with ``MOUTH_RINGS`` = ``rings``."""
    if rings is not None:
        monkeypatch.setattr(pipeline, "MOUTH_RINGS", rings)
        pipeline.mouth_weights.cache_clear()
    try:
        V, fv, fs, truth = load_head(name)
        result = fit_landmarks(V, fv, fs, prior=load_prior().without(key))
    finally:
        pipeline.mouth_weights.cache_clear()
    return result, errors_mm(result, truth)


@pytest.fixture(scope="module")
def fine_fit():
    return _fit("asian_male_fine", ASIAN_MALE)


def test_mouth_weights_cut_the_pocket_only_near_the_mouth():
    t = load_template()
    w = pipeline.mouth_weights()
    assert w.shape == t.weights.shape and np.all(w <= t.weights)
    cut = np.flatnonzero(w < t.weights)
    assert len(cut) > 20  # the second and third rings into the mouth pocket
    near = np.zeros(t.n, bool)
    for name in ("sto", "ch_l", "ch_r"):
        near |= np.linalg.norm(t.V - t.V[t.landmarks[name]], axis=1) < pipeline.MOUTH_RADIUS_MM / 100.0
    assert near[cut].all()  # nothing changes away from the mouth (the eye sockets keep 3 rings)
    mirror = lm.mirror_vertex_map(t.V + t.offset, tol=1e-4)
    ok = mirror >= 0
    assert np.array_equal(w[ok], w[mirror[ok]])  # symmetric, as the template's
    # the mouth corners and the lip seam keep no data; the visible lips keep all of it
    assert w[t.landmarks["ch_l"]] == 0 and w[t.landmarks["ls"]] == 1 and w[t.landmarks["li"]] == 1


def test_every_stage_runs_its_iterations(fine_fit):
    """Each stage runs at least its :data:`pipeline.PRIOR_MIN_ITERATIONS`, at most
    :data:`pipeline.PRIOR_ITERATIONS`; the lower stiffnesses all of them."""
    stages = fine_fit[0].report["nonrigid"]["stages"]
    least = pipeline.PRIOR_MIN_ITERATIONS
    assert len(stages) == len(pipeline.PRIOR_SCHEDULE) == len(least)
    assert all(m <= s["iterations"] <= pipeline.PRIOR_ITERATIONS for s, m in zip(stages, least))
    assert [s["iterations"] for s in stages[3:]] == [pipeline.PRIOR_ITERATIONS] * (len(stages) - 3)


def test_mouth_corners_hold_on_a_finely_sampled_head(fine_fit, monkeypatch):
    """asian_male at decimation 0.5: ch within 5 mm (measured 3.75 / 3.76); with the template's 3
    rings into the pocket it sinks back into it (measured 6.09 / 6.07)."""
    err = fine_fit[1]
    assert max(err["ch_l"], err["ch_r"]) <= 5.0
    _, deep = _fit("asian_male_fine", ASIAN_MALE, monkeypatch, rings=3)
    assert min(deep["ch_l"], deep["ch_r"]) > max(err["ch_l"], err["ch_r"]) + 1.0


def test_ears_do_not_follow_a_change_at_the_mouth(monkeypatch):
    """female_old's ear landmarks with 1 or 3 mouth rings: within 0.5 mm of each other (measured
    0.0003 mm; 0.64 mm with 4 iterations a stage; with a stage ending once 90 % of the vertices
    settle, 1.23 mm: the lobe jumped, sba 4.8 -> 6.0 mm)."""
    one, _ = _fit("female_old", FEMALE)
    three, _ = _fit("female_old", FEMALE, monkeypatch, rings=3)
    moved = [
        np.linalg.norm(np.subtract(one.landmarks[k]["position"], three.landmarks[k]["position"]))
        for k in EARS
    ]
    assert 1000.0 * max(moved) < 0.5
