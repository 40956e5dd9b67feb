"""The exact crossings of the row field (``core/wrinkles/rowroots.py``) on mesh edges across a curved
line: at the level to rounding where the field is continuous, never farther from it than the
regula falsi they replace, and the same crossing a bisection of the field itself finds."""

import functools

import numpy as np
import pytest

from headaging_addon.core import mesh as cmesh
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.refine.cut import regula_falsi
from headaging_addon.core.surface import prepare_surface
from headaging_addon.core.wrinkles import erosion as E
from headaging_addon.core.wrinkles import rows
from headaging_addon.core.wrinkles.rowroots import line_roots
from headaging_addon.core.wrinkles.spec import WrinkleSpec


@functools.lru_cache(maxsize=4)
def crossings(path, width):
    """The forehead line of issue 14 on the sample head (curved line on a curved surface) at
    ``width``: its row field, and every edge of the mesh near it with each of its rows' levels the
    edge's ends bracket."""
    m = read_obj(path)
    surf = prepare_surface(m.V, m.face_verts, m.face_starts)
    points = [[-0.423, 7.94, 1.263], [0.0, 8.0, 1.395], [0.423, 7.94, 1.263]]
    spec = WrinkleSpec(name="forehead", points=points, depth=0.006, width=width, taper=0.15)
    path = rows.planned_path(surf, spec)
    line = E.Polyline(path.points)
    field = rows.LineField(surf, line, path.faces)
    edges = cmesh.unique_edges(m.face_verts, m.face_starts)[0]
    near = line.closest(m.V)[0] < 1.5 * spec.width
    edges = edges[near[edges[:, 0]] | near[edges[:, 1]]]
    phi = field(m.V)
    t, _, _, _ = rows.profile_rows()
    levels = np.concatenate([-t[::-1], [0.0], t]) * spec.width
    lo, hi = np.minimum(phi[edges[:, 0]], phi[edges[:, 1]]), np.maximum(phi[edges[:, 0]], phi[edges[:, 1]])
    e, k = np.nonzero((lo[:, None] < levels[None, :]) & (hi[:, None] > levels[None, :]))
    a, b = edges[e, 0], edges[e, 1]
    return field, m.V[a], m.V[b] - m.V[a], levels[k], phi[a], phi[b]


@pytest.mark.parametrize("width", [0.03, 0.12])
def test_crossings_are_exact_and_never_farther_from_the_level_than_the_regula_falsi(hm08_dir, width):
    field, A, D, c, pa, pb = crossings(str(hm08_dir / "head_skin.obj"), width)
    assert len(c) > 150
    guess = (c - pa) / (pb - pa)
    u, f, found = line_roots(field, A, D, c, guess)
    assert found.mean() > 0.97
    scale = np.abs(pb - pa)
    # f is the field at u, minus the level: check it against a fresh evaluation
    assert np.array_equal(f[found], field(A[found] + u[found, None] * D[found]) - c[found])
    exact = np.abs(f) <= 1e-12 * scale
    # the others lie where the field jumps across the level (the side changes across the line
    # where an edge passes it at a height): as far from it on both sides, of opposite signs
    ends = [field(A + (u + step)[:, None] * D) - c for step in (-1e-9, 1e-9)]
    jump = (np.sign(ends[0]) == -np.sign(ends[1])) & (np.minimum(*np.abs(ends)) > 0.5 * np.abs(f))
    assert (exact | jump)[found].all() and exact[found].mean() > 0.9
    assert (c[jump & ~exact] == 0.0).all()  # (on these heads: at the line itself)
    _, err = regula_falsi(field, A, D, c, pa - c, pb - c)  # what the cut took before, on the same sides
    assert (np.abs(f) <= err + 1e-12 * scale)[exact].all()
    assert (np.abs(f) <= 1.001 * err)[jump & ~exact].all()  # both at the jump (it varies along the side)


@pytest.mark.parametrize("width", [0.03, 0.12])
def test_exact_crossings_are_the_crossings_a_bisection_of_the_field_finds(hm08_dir, width):
    field, A, D, c, pa, pb = crossings(str(hm08_dir / "head_skin.obj"), width)
    u, f, found = line_roots(field, A, D, c, (c - pa) / (pb - pa))
    exact = found & (np.abs(f) <= 1e-12 * np.abs(pb - pa))
    lo, hi = np.zeros(len(c)), np.ones(len(c))
    below = pa < c  # the field's side of the level at u = 0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        same = (field(A + mid[:, None] * D) < c) == below
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    agree = np.abs(u - 0.5 * (lo + hi)) <= 1e-9
    assert agree[exact].mean() > 0.99
    # from a poor start (the middle of every side: the guesses of snapped ends are off) the same
    u2, f2, found2 = line_roots(field, A, D, c, np.full(len(c), 0.5))
    assert (found2[exact] & (np.abs(u2 - u) <= 1e-9)[exact]).mean() > 0.99
