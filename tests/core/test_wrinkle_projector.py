"""The wrinkle line's table-driven projection gives bit-for-bit what the direct search gives.

The direct search (rebuild the candidate faces around each point's face on every pass, then
:func:`closest_on_faces`) is how the smoothing projected before the tables; it is written out
here as the reference.
"""

import numpy as np
import pytest

from headaging_addon.core import mesh
from headaging_addon.core import wrinkle_path as wp
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.surface import closest_on_faces, faces_near_faces, prepare_surface


class DirectProjector:
    """Reference: the per-pass direct search (no tables)."""

    def __init__(self, surface):
        self.surface = surface

    def project(self, P, faces, walks=10):
        faces = np.asarray(faces, dtype=np.int64)
        for _ in range(walks):
            owner, cand = faces_near_faces(self.surface, faces)
            Q, f, _ = closest_on_faces(self.surface, P, owner, cand)
            if np.array_equal(f, faces):
                break
            faces = f
        return Q, f

    def planes(self, faces):
        return wp._face_planes(self.surface, np.asarray(faces, dtype=np.int64))


def mixed_grid(n=30, amp=1.5):
    """A wavy grid of quads with every third quad split into two triangles (alternating
    diagonals), so faces have 1 or 2 fan triangles and rings of different sizes."""
    c = np.arange(n + 1, dtype=np.float64)
    xs, ys = np.meshgrid(c, c)
    z = amp * np.sin(xs / 4.0) * np.cos(ys / 5.0)
    V = np.stack([xs.ravel(), ys.ravel(), z.ravel()], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    faces = []
    for i in range(n):
        for j in range(n):
            a, b, cc, d = idx[i, j], idx[i, j + 1], idx[i + 1, j + 1], idx[i + 1, j]
            if (i + 2 * j) % 3 == 0:
                faces += [[a, b, cc], [a, cc, d]] if (i + j) % 2 else [[a, b, d], [b, cc, d]]
            else:
                faces.append([a, b, cc, d])
    return V, *mesh.faces_from_lists(faces)


_CACHE = {}


@pytest.fixture
def head_surface(hm08_dir):
    if "head" not in _CACHE:
        m = read_obj(hm08_dir / "head_skin.obj")
        _CACHE["head"] = prepare_surface(m.V, m.face_verts, m.face_starts)
    return _CACHE["head"]


def test_projection_matches_the_direct_search_while_the_tables_grow():
    V, fv, fs = mixed_grid()
    surf = prepare_surface(V, fv, fs)
    rng = np.random.default_rng(7)
    proj, ref = wp._Projector(surf), DirectProjector(surf)
    grown = []
    for batch in range(6):
        # points near the surface, started on faces a few rings away so that they walk
        # (and reach faces the tables do not hold yet)
        f_true = rng.integers(0, len(fs) - 1, 40)
        corners = fv[fs[f_true]]
        P = V[corners] + rng.normal(scale=[0.6, 0.6, 0.2], size=(40, 3))
        start = np.array([wp._s.faces_around(surf, [v])[0] for v in np.clip(corners + rng.integers(-3, 4, 40), 0, len(V) - 1)])
        Q1, f1 = proj.project(P, start.copy())
        Q0, f0 = ref.project(P, start.copy())
        np.testing.assert_array_equal(f1, f0)
        np.testing.assert_array_equal(Q1, Q0)
        N1, C1 = proj.planes(f1)
        N0, C0 = ref.planes(f1)
        np.testing.assert_array_equal(N1, N0)
        np.testing.assert_array_equal(C1, C0)
        grown.append(len(proj.known))
    assert grown[-1] > grown[0]  # the test did exercise the growth
    assert proj.store.shape[1] == 2  # faces with one and with two fan triangles in one store


def test_vertex_on_a_shared_corner_keeps_the_direct_tie_break():
    """A point exactly on a mesh vertex is equally close to every face around it: the face
    chosen must be the one the direct search chooses (the first in face order)."""
    V, fv, fs = mixed_grid(12)
    surf = prepare_surface(V, fv, fs)
    verts = np.arange(14, 150, 7)
    start = np.array([wp._s.faces_around(surf, [v])[-1] for v in verts])
    Q1, f1 = wp._Projector(surf).project(V[verts], start.copy())
    Q0, f0 = DirectProjector(surf).project(V[verts], start.copy())
    np.testing.assert_array_equal(f1, f0)
    np.testing.assert_array_equal(Q1, Q0)


@pytest.mark.parametrize("which", ["grid", "head2", "head3"])
def test_wrinkle_path_is_bit_for_bit_the_direct_one(which, monkeypatch, request):
    if which == "grid":
        V, fv, fs = mixed_grid(40)
        surf = prepare_surface(V, fv, fs)
        kwargs = dict(points=[[3.2, 4.1, 0.0], [20.0, 27.5, 0.0], [35.5, 30.2, 0.0]], tolerance=3.0)
    else:
        surf = request.getfixturevalue("head_surface")
        pts = [[-0.423, 7.94, 1.263], [0.423, 7.94, 1.263]]
        if which == "head3":
            pts.insert(1, [0.0, 8.0, 1.395])
        kwargs = dict(points=pts)
    fast = wp.wrinkle_path(surf, **kwargs)
    monkeypatch.setattr(wp, "_Projector", DirectProjector)
    direct = wp.wrinkle_path(surf, **kwargs)
    np.testing.assert_array_equal(fast.points, direct.points)
    np.testing.assert_array_equal(fast.faces, direct.faces)
    np.testing.assert_array_equal(fast.controls, direct.controls)


def test_unique_ints_in_both_widths():
    from headaging_addon.core.surface import unique_ints

    keys = np.array([7, 3, 7, 0, 2**40, 3], dtype=np.int64)
    np.testing.assert_array_equal(unique_ints(keys, 2**41), [0, 3, 7, 2**40])
    small = keys[keys < 100]
    out = unique_ints(small, 100)
    assert out.dtype == np.int64
    np.testing.assert_array_equal(out, [0, 3, 7])


def test_projecting_no_points_gives_empty_arrays():
    V, fv, fs = mixed_grid(4)
    Q, f = wp._Projector(prepare_surface(V, fv, fs)).project(np.zeros((0, 3)), np.zeros(0, np.int64))
    assert Q.shape == (0, 3) and f.shape == (0,) and f.dtype == np.int64
