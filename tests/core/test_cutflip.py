"""The edge flips of the aligned cut (core.refine.cutflip) and the line field's kept values.

The flip rounds after the first only look at the pairs next to the last round's flips and gainers,
keep the triangles' smallest angles up to date instead of measuring them again and sort the
half-edges from the last round's order: these tests check that this ends where a full round (every
pair looked at, every angle measured, a fresh sort) finds nothing more to flip.
"""

import numpy as np

from headaging_addon.core import mesh as cmesh
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.refine import cutflip
from headaging_addon.core.refine.cut import CutField, CutWork
from headaging_addon.core.refine.cutfix import repair_hanging
from headaging_addon.core.refine.tables import Neighbourhood
from headaging_addon.core.surface import prepare_surface
from headaging_addon.core.wrinkles import plan as wplan
from headaging_addon.core.wrinkles.erosion import Polyline
from headaging_addon.core.wrinkles.rows import LineField, along_cut_field, line_cut_field


def _grid(n=14):
    c = np.arange(n, dtype=np.float64)
    xs, ys = np.meshgrid(c, c)
    V = np.stack([xs.ravel(), ys.ravel(), 0.4 * np.sin(xs.ravel() / 3.0)], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    F = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1).reshape(-1, 4)
    return (V, *cmesh.faces_from_array(F))


def _cut(V, fv, fs, fields):
    """The work of a cut along ``fields``, triangulated and repaired, not flipped."""
    work = CutWork(V, fv, fs, Neighbourhood(len(V), fv, fs))
    for b, field in enumerate(fields):
        work._batch = b
        work.cut(field, 10**6)
    work.triangulate()
    repair_hanging(work)
    return work


def _cut_work():
    """A grid cut along wavy rows (constraining) and then across them, triangulated, not flipped."""
    V, fv, fs = _grid()
    faces = np.arange(len(fs) - 1)
    rows = CutField(
        faces, lambda X: X[:, 1] + 0.7 * np.sin(X[:, 0] / 2.0), np.linspace(2.3, 10.1, 9), np.full(9, 0.02)
    )
    across = CutField(
        faces, lambda X: X[:, 0] + 0.2 * X[:, 1], np.linspace(1.7, 11.3, 7), np.full(7, 0.1), False
    )
    return _cut(V, fv, fs, (rows, across))


def _full_round(work):
    """One flip round from scratch on the flipped work: every pair looked at, angles measured again."""
    tris = np.flatnonzero(work.alive & (work.tinit >= 0))
    verts, inv = np.unique(work.tv[tris], return_inverse=True)
    X = work.X(verts)
    tv = inv.reshape(-1, 3)
    tri_min = cutflip._min_angle(X[tv])
    L = cutflip._labels(work, verts)
    state = cutflip._flip_round(work, tris, tv, work.tinit[tris], X, L, tri_min, None, np.ones(len(tv), bool))
    return state, tv, verts


def test_flip_rounds_end_where_a_full_round_finds_nothing_to_flip():
    work = _cut_work()
    tris = np.flatnonzero(work.alive & (work.tinit >= 0))
    before = cutflip._min_angle(work.X(work.tv[tris].reshape(-1)).reshape(-1, 3, 3))
    flipped = work.tv[tris].copy()
    cutflip.improve_angles(work)
    assert not np.array_equal(work.tv[tris], flipped)  # the cut leaves pairs to flip
    after = cutflip._min_angle(work.X(work.tv[tris].reshape(-1)).reshape(-1, 3, 3))
    assert after.min() >= before.min() and after.mean() > before.mean()
    state, tv, verts = _full_round(work)
    assert state is None  # nothing gains any more
    assert np.array_equal(verts[tv], work.tv[tris])


def test_flip_rounds_give_what_full_rounds_give_on_the_forehead_line(hm08_dir):
    """The hm08 forehead line flips in every one of the rounds: the same triangles as rounds that
    look at every pair and measure every angle again."""
    m = read_obj(hm08_dir / "head_skin.obj")
    surf = prepare_surface(m.V, m.face_verts, m.face_starts)
    spec = wplan.WrinkleSpec(
        name="forehead",
        points=[[-0.423, 7.94, 1.263], [0.0, 8.0, 1.395], [0.423, 7.94, 1.263]],
        depth=0.006,
        width=0.03,
    )
    (s, path, line, verts), *_ = wplan._lines_and_bands(surf, [spec], lambda *a: None, "aligned")[0]
    rows = line_cut_field(surf, s, line, path.faces, verts)
    fields = (rows, along_cut_field(s, line, rows, surf))
    work, full = (_cut(surf.V, surf.face_verts, surf.face_starts, fields) for _ in range(2))
    cutflip.improve_angles(work)
    tris = np.flatnonzero(full.alive & (full.tinit >= 0))
    verts, inv = np.unique(full.tv[tris], return_inverse=True)
    X, tv, rounds = full.X(verts), inv.reshape(-1, 3), 0
    L = cutflip._labels(full, verts)
    for _ in range(cutflip.MAX_ROUNDS):
        state = cutflip._flip_round(
            full, tris, tv, full.tinit[tris], X, L, cutflip._min_angle(X[tv]), None, np.ones(len(tv), bool)
        )
        if state is None:
            break
        rounds += 1
    assert rounds > 2  # several rounds flip here
    assert np.array_equal(work.tv[tris], verts[tv])
    assert np.array_equal(work.tcw[tris], full.tcw[tris])


def test_flips_keep_every_constraining_row_an_edge_chain():
    work = _cut_work()
    tris = np.flatnonzero(work.alive & (work.tinit >= 0))

    def row_edges():
        T = work.tv[tris]
        edges = np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1)
        on = [
            (a, b)
            for a, b in np.unique(edges, axis=0).tolist()
            if set(work.labels.get(a, ())) & set(work.labels.get(b, ()))
        ]
        return set(on)

    kept = row_edges()
    assert kept
    cutflip.improve_angles(work)
    assert kept <= row_edges()


def test_half_edge_order_from_the_last_round_is_the_stable_sort():
    rng = np.random.default_rng(3)
    distinct = rng.permutation(10_000)[:630] * 7919  # distinct keys, in no order
    key = np.concatenate([np.repeat(distinct[:400], 2), distinct[400:600]])  # inner edges: twice
    rng.shuffle(key)
    order = np.argsort(key, kind="stable")
    changed = rng.choice(len(key), 60, replace=False)  # flipped triangles' half-edges get new keys
    new = key.copy()
    new[changed] = np.repeat(distinct[600:630], 2)
    assert np.array_equal(cutflip._sort_halves(new, order), np.argsort(new, kind="stable"))
    new[changed[:3]] = new[changed[3]]  # a key four times: the plain stable sort
    assert np.array_equal(cutflip._sort_halves(new, order), np.argsort(new, kind="stable"))


def test_line_field_returns_fresh_values_after_its_input_changes_in_place():
    V, fv, fs = _grid()
    surf = prepare_surface(V, fv, fs)
    line = Polyline(np.array([[1.0, 6.2, 0.3], [6.0, 6.6, 0.3], [12.0, 6.1, 0.2]]))
    field = LineField(surf, line, np.zeros(3, np.int64))
    X = V[::5].copy()
    first = field(X)
    assert np.array_equal(field(X), first)  # kept: the same values
    X[:, 1] += 1.0
    moved = field(X)
    assert np.array_equal(moved, LineField(surf, line, np.zeros(3, np.int64))(X))
    assert not np.allclose(moved, first)
    moved[:] = 0.0  # the caller's copy: the kept values stay
    assert not np.allclose(field(X), 0.0)
