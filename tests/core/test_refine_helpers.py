"""The small array helpers behind the refinement plan's speed (refine_bisect, refine_smooth) against
the plain numpy operations they replace, on random data."""

import numpy as np
import pytest

from headaging_addon.core import mesh, refine
from headaging_addon.core import refine_bisect as rb
from headaging_addon.core import refine_smooth as rs


@pytest.mark.parametrize("shape", [(50, 3), (50, 2, 4), (50,)])
def test_rows_is_fancy_indexing(shape):
    rng = np.random.default_rng(1)
    A = rng.random(shape)
    idx = rng.integers(-len(A), len(A), 200)
    assert np.array_equal(rb.rows(A, idx), A[idx])
    idx2 = rng.integers(0, len(A), (30, 4))
    assert np.array_equal(rb.rows(A, idx2), A[idx2])


@pytest.mark.parametrize("seed", range(5))
def test_not_in_sorted_is_setdiff(seed):
    rng = np.random.default_rng(seed)
    a = rng.permutation(rng.choice(100, size=rng.integers(0, 40), replace=False))
    b = np.unique(rng.integers(0, 100, rng.integers(0, 40)))
    assert np.array_equal(rb.not_in_sorted(a, b), np.setdiff1d(a, b, assume_unique=True))
    assert np.array_equal(rb.not_in_sorted(np.sort(a), b), np.setdiff1d(a, b))


def test_distinct_is_unique_with_inverse():
    rng = np.random.default_rng(7)
    pool = np.unique(rng.integers(0, 10_000, 300))
    values = rng.choice(pool[::3], 1000)
    got, inverse = rs._distinct(values, pool)
    want, want_inverse = np.unique(values, return_inverse=True)
    assert np.array_equal(got, want) and np.array_equal(inverse, want_inverse)
    assert np.array_equal(got[inverse], values)


def test_columns_keep_defaults_through_growth():
    c = rb.Columns(a=((2,), np.int64), flag=((), bool, True), tri=((2,), np.int64, -1))
    first = c.append(a=np.arange(6).reshape(3, 2))
    c.tri[first[1]] = [4, 5]
    c.flag[first[0]] = False
    more = c.append(a=np.ones((10_000, 2), np.int64), flag=np.zeros(10_000, bool))  # forces a regrowth
    assert c.size == 10_003 and np.array_equal(more, np.arange(3, 10_003))
    assert np.array_equal(c.view("a")[:3], np.arange(6).reshape(3, 2))
    assert c.view("flag").tolist()[:3] == [False, True, True] and not c.view("flag")[3:].any()
    assert c.view("tri")[1].tolist() == [4, 5] and np.all(np.delete(c.view("tri"), 1, axis=0) == -1)
    last = c.append(a=np.zeros((2, 2), np.int64))  # defaults again for columns left out
    assert np.all(c.view("tri")[last] == -1) and np.all(c.view("flag")[last])


def test_added_faces_are_grouped_by_source_in_creation_order():
    V, F = np.meshgrid(np.linspace(0, 1, 9), np.linspace(0, 1, 9))
    V = np.stack([V.ravel(), F.ravel(), 0.1 * np.sin(4 * V.ravel())], axis=1)
    idx = np.arange(81).reshape(9, 9)
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1).reshape(-1, 4)
    faces = [list(q) for q in quads[::2]]
    faces += [t for q in quads[1::2] for t in ([q[0], q[1], q[2]], [q[0], q[2], q[3]])]
    fv, fs = mesh.faces_from_lists(faces)
    target = np.where(np.linalg.norm(V[:, :2] - 0.5, axis=1) < 0.3, 0.03, np.inf)
    for smooth in (False, True):
        plan = refine.plan_refinement(V, fv, fs, target, smooth=smooth)
        assert plan.n_new_verts > 50
        assert np.all(np.diff(plan.face_source) >= 0)
        assert np.array_equal(np.unique(plan.face_source), plan.removed_faces)
        again = refine.plan_refinement(V, fv, fs, (np.flatnonzero(np.isfinite(target)),
                                                   target[np.isfinite(target)]),
                                       topology=refine.prepare_refinement(len(V), fv, fs), smooth=smooth)
        assert again.to_dict() == plan.to_dict()
