"""The hm08 face masks carried to a fitted head (core/fit/masks).

Truth on the remeshed test heads: the same masks carried through the true correspondence (the
hm08 derived head the test head was made from, ``tests/data/hm08/head_<group>.obj``, placed by
the exact similarity of its 38 landmark vertices onto the stored true landmark positions).
"""

import json
from pathlib import Path

import numpy as np
import pytest

from headaging_addon.core import mesh
from headaging_addon.core.fit import align, fit_landmarks
from headaging_addon.core.fit import masks as fm
from headaging_addon.core.fit.template import load_template
from headaging_addon.core.objfile import read_obj

DATA = Path(__file__).resolve().parents[1] / "data"
#: least overlap (intersection over union of the vertices above 0.5) with the true masks
MIN_IOU = {"face": 0.9, "lips": 0.7, "eyelids": 0.75, "ears": 0.9}


def test_masks_are_the_four_hm08_regions_symmetric_left_right():
    from headaging_addon.core import landmarks as lm

    names, values = fm.load_masks()
    t = load_template()
    assert names == ("face", "lips", "eyelids", "ears") and values.shape == (t.n, 4)
    assert values.min() >= 0 and values.max() == 1
    inside = {n: values[:, k] > 0.5 for k, n in enumerate(names)}
    L = t.landmarks
    assert inside["face"][L["prn"]] and inside["lips"][L["ls"]] and inside["ears"][L["pra_l"]]
    assert not inside["face"][L["t_l"]] and not inside["lips"][L["prn"]]
    mirror = lm.mirror_vertex_map(t.V + t.offset, tol=1e-4)
    ok = mirror >= 0
    for k in range(4):
        same = (values[ok, k] > 0.5) == (values[mirror[ok], k] > 0.5)
        assert same.mean() > 0.97


def test_carrying_onto_the_template_itself_gives_its_values():
    t = load_template()
    _, values = fm.load_masks()
    out, dist = fm.carry_values(t.V, values, t.V, 1e-6)
    assert np.allclose(out, values) and dist.max() < 1e-9
    # a point half-way along an edge gets the mean of its ends; one far away gets 0
    i, j = t.edges[100]
    P = np.array([0.5 * (t.V[i] + t.V[j]), t.V[i] + [0.0, 50.0, 0.0]])
    out, _ = fm.carry_values(t.V, values, P, 0.01)
    assert np.allclose(out[0], 0.5 * (values[i] + values[j])) and np.all(out[1] == 0)


def _truth_masks(name, V, limit):
    d = np.load(DATA / f"fit_head_{name}.npz")
    source = read_obj(str(DATA / "hm08" / json.loads(str(d["source"]))["head"]))
    t = load_template()
    idx = [t.landmarks[k] for k in d["landmark_names"].tolist()]
    placed = align.umeyama(source.V[idx], d["landmark_positions"]).apply(source.V)
    return fm.carry_values(placed, fm.load_masks()[1], V, limit)[0]


@pytest.mark.parametrize("name", ["male_old", "asian_male"])
def test_masks_follow_the_fit_and_beat_the_rigid_alignment(name):
    d = np.load(DATA / f"fit_head_{name}.npz")
    V = d["V"].astype(np.float64)
    result = fit_landmarks(V, *mesh.faces_from_array(d["F"]))
    carried = fm.carry_masks(result, V)
    limit = fm.MAX_DISTANCE_MM / 1000.0 / result.metres_per_unit
    truth = _truth_masks(name, V, limit)
    names, values = fm.load_masks()
    rigid, _ = fm.carry_values(result.similarity.apply(load_template().V), values, V, limit)

    def iou(a, b):
        return np.sum((a > 0.5) & (b > 0.5)) / np.sum((a > 0.5) | (b > 0.5))

    for k, region in enumerate(names):
        assert carried[region].shape == (len(V),)
        assert iou(carried[region], truth[:, k]) >= MIN_IOU[region], region
        assert np.abs(carried[region] - truth[:, k]).mean() < 0.03, region
    # the non-rigid fit is what carries the small regions: the rigid pose alone misses them
    for region in ("lips", "eyelids"):
        k = names.index(region)
        assert iou(carried[region], truth[:, k]) > iou(rigid[:, k], truth[:, k]) + 0.1
