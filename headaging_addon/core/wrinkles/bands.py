"""A wrinkle's band on the mesh and the refined patch around all bands (Skorkovská et al., ICCS 2017).

The band of a wrinkle is the set of vertices its erosion may move (:func:`.erosion.band`); here
are the checks of the faces there (:func:`check_band_faces`), the target edge lengths that the
refinement plan gets from each band (:func:`band_targets`), and :class:`Patch`, the refined
mesh around the bands on which the erosion and the fold-over check are evaluated.
"""

from __future__ import annotations

import numpy as np

from .. import mesh as _mesh
from .. import surface as _s
from ..arrays import not_in_sorted
from ..errors import MeshError


def check_band_faces(surface, verts, name):
    """n-gons, zero-area faces and non-manifold edges among the faces around ``verts``."""
    faces = _s.faces_around(surface, verts)
    fs = surface.face_starts
    sizes = fs[faces + 1] - fs[faces]
    if (sizes > 4).any():
        f = int(faces[sizes > 4][0])
        raise MeshError(
            f"wrinkle '{name}': face {f} in the band has {int(sizes[sizes > 4][0])} corners "
            "(only triangles and quads can be refined; triangulate the mesh there)"
        )
    owner, corner, nxt = _s.face_corner_ids(surface, faces)
    fv = surface.face_verts
    a, b = np.take(fv, corner), np.take(fv, nxt)
    # coordinate by coordinate (np.take; the same products, sums and norms as row-wise
    # cross products and np.linalg.norm)
    A = np.take(surface.V, a, axis=0).T  # (np.take of a column of V would copy the column first)
    B = np.take(surface.V, b, axis=0).T
    cross = _mesh.cross_columns(A, B)
    S = [np.bincount(owner, c, minlength=len(faces)) for c in cross]
    area = np.sqrt(S[0] * S[0] + S[1] * S[1] + S[2] * S[2])
    E = [B[j] - A[j] for j in range(3)]
    edge = np.sqrt(E[0] * E[0] + E[1] * E[1] + E[2] * E[2])
    # corners come face by face (face_corner_ids), so each face's longest edge is one reduceat
    longest = (
        np.maximum.reduceat(edge, np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]]))
        if len(faces)
        else np.zeros(0)
    )
    flat = area <= 1e-9 * longest**2  # collinear corners or collapsed edges (area is twice the face's)
    if flat.any():
        raise MeshError(f"wrinkle '{name}': face {int(faces[flat][0])} in the band is degenerate (zero area)")
    n = surface.n
    k = _repeated(np.minimum(a, b) * n + np.maximum(a, b), 3)
    if k is not None:
        raise MeshError(
            f"wrinkle '{name}': edge {k // n}-{k % n} in the band is shared by more than two "
            "faces (non-manifold)"
        )
    k = _repeated(a * n + b, 2)
    if k is not None:
        raise MeshError(
            f"wrinkle '{name}': the faces at edge {k // n}-{k % n} in the band are oriented "
            "inconsistently (flip their normals to match)"
        )
    return float(edge.max(initial=0.0))


def _repeated(keys, times):
    """The smallest of the int ``keys`` that occurs ``times`` times or more, else None.

    Sorted keys instead of ``np.unique(..., return_counts=True)``: a key used ``times`` times
    has itself ``times - 1`` places on; the first such is the smallest, as unique would report.
    """
    s = np.sort(keys)
    hit = np.flatnonzero(s[times - 1 :] == s[: len(s) - times + 1])
    return int(s[hit[0]]) if len(hit) else None


def unit_rows(N):
    """Rows of ``N`` (m, 3) scaled to unit length (zero rows stay zero)."""
    norm = _s.row_norms(N)[:, None]  # (the same values as np.linalg.norm, faster)
    return N / np.where(norm > 0, norm, 1.0)


class Patch:
    """The refined mesh around the bands: positions, faces (local indices) and the displacement
    normals (:func:`.plan.displacement_normals`)."""

    def __init__(self, surface, plan, touched):
        n, p = surface.n, plan.n_new_verts
        self.n = n
        removed = plan.removed_faces
        faces = _s.faces_around(surface, touched)
        faces = not_in_sorted(faces, removed)
        owner, cv = _s.face_corners(surface, faces)
        sizes = np.bincount(owner, minlength=len(faces))
        fv = np.concatenate([cv, plan.face_verts])
        fs = np.concatenate([[0], np.cumsum(sizes), len(cv) + plan.face_starts[1:]]).astype(np.int64)
        # patch vertices: the base ones used here (sorted), then every new vertex in order
        base = _s.unique_ints(np.concatenate([cv, plan.face_verts[plan.face_verts < n], touched]), n)
        self.base = base
        self.ids = np.concatenate([base, np.arange(n, n + p, dtype=np.int64)])
        mark = _s.local_index(surface, base)  # base vertex -> patch index (no searchsorted)
        try:
            self.fv = np.where(fv < n, np.take(mark, np.minimum(fv, n - 1)), fv - n + len(base))
        finally:
            _s.release(surface, base)
        self.fs = fs
        W = plan.vert_weights if p else None
        self.X = np.concatenate([surface.V[base], W @ surface.V if p else np.zeros((0, 3))])
        self.N = np.concatenate(
            [surface.normals[base], unit_rows(W @ surface.normals) if p else np.zeros((0, 3))]
        )

    def local(self, verts):
        """Patch indices of refined-mesh vertices ``verts`` (all in the patch)."""
        nb = len(self.base)
        return np.where(
            verts < self.n, np.searchsorted(self.base, np.minimum(verts, self.n - 1)), verts - self.n + nb
        )

    def faces_touching(self, local_verts):
        """Faces (as fv, fs over patch indices, in patch face order) that use any of ``local_verts``."""
        hit = np.zeros(len(self.ids), bool)
        hit[local_verts] = True
        sizes = np.diff(self.fs)
        use = np.add.reduceat(hit[self.fv], self.fs[:-1]) > 0 if len(sizes) else np.zeros(0, bool)
        return self.fv[np.repeat(use, sizes)], np.concatenate([[0], np.cumsum(sizes[use])]).astype(np.int64)


def band_targets(spec, line, X, verts, dist, h, h_band, d=None):
    """Target edge lengths ``(verts (t,), target (t,))`` of the band vertices that need one.

    ``X`` (b, 3) positions and ``dist`` (b,) graph distances of the band ``verts`` to the line, ``h`` the longest edge of the
    faces the line crosses, ``h_band`` the longest edge of the faces around the band. Steep zone
    (``dist <= groove_fraction * width + h``): :attr:`WrinkleSpec.target_edge`; elsewhere
    :attr:`WrinkleSpec.shoulder_edge`. A band vertex whose every point within ``h_band`` has zero
    erosion gets none: straight distance to the line at least ``width + h_band``, or at least
    ``h_band`` beyond the plane across either end (the taper is 0 there). Edges from it toward the
    profile are still cut down by the target of their other end.
    """
    d = line.closest(X)[0] if d is None else d  # straight distances of X when known
    beyond = line.past_ends(X)  # distance past the plane across an end
    needs = (d < spec.width + h_band) & (beyond < h_band)
    steep = dist[needs] <= spec.groove_fraction * spec.width + h
    return verts[needs], np.where(steep, spec.target_edge, spec.shoulder_edge)


def longest_edge(surface, faces):
    """Length of the longest edge of the faces ``faces`` (ids, repeats allowed), object units."""
    _, corner, nxt = _s.face_corner_ids(surface, np.unique(faces))
    V, fv = surface.V, surface.face_verts
    return float(np.linalg.norm(V[fv[nxt]] - V[fv[corner]], axis=1).max())


def new_vertices_of(plan, patch, lines):
    """For each wrinkle, the new vertices (p,) bool whose erosion it evaluates.

    Those interpolated from one of its band vertices (bands may overlap, so a vertex can belong
    to several), and the transition ring's vertices (interpolated from no band vertex) go to the
    wrinkle with the nearest line.
    """
    p = plan.n_new_verts
    if len(lines) == 1:
        return [np.ones(p, bool)]
    W = plan.vert_weights.tocsr()
    parents = patch.local(W.indices)  # every parent is a corner of a replaced face: in the patch
    touch = []
    for first in range(0, len(lines), 62):  # one bit per wrinkle: one pass over the weights per 62
        group = lines[first : first + 62]
        mark = np.zeros(len(patch.ids), np.int64)
        for bit, (_, _, _, verts) in enumerate(group):
            mark[patch.local(verts)] |= np.int64(1) << np.int64(bit)
        rows = np.bitwise_or.reduceat(mark[parents], W.indptr[:-1])  # every row has a parent
        touch += [(rows >> np.int64(bit)) & 1 == 1 for bit in range(len(group))]
    loose = np.flatnonzero(~np.logical_or.reduce(touch))
    if len(loose):
        X = patch.X[patch.local(patch.n + loose)]
        nearest = np.argmin([line.closest(X)[0] for _, _, line, _ in lines], axis=0)
        for i, t in enumerate(touch):
            t[loose[nearest == i]] = True
    return touch


def base_edges_split(surface, plan, new_rows):
    """Number of base edges that new vertices ``new_rows`` (indices into the plan) lie on."""
    W = plan.vert_weights.tocsr()
    counts = np.diff(W.indptr)[new_rows]
    two = new_rows[counts == 2]
    if not len(two):
        return 0
    a, b = W.indices[W.indptr[two]], W.indices[W.indptr[two] + 1]
    n = surface.n
    keys = np.unique(np.minimum(a, b).astype(np.int64) * n + np.maximum(a, b))
    _, corner, nxt = _s.face_corner_ids(surface, _s.faces_around(surface, np.unique(np.concatenate([a, b]))))
    fv = surface.face_verts
    u, v = fv[corner], fv[nxt]
    edges = np.unique(np.minimum(u, v) * n + np.maximum(u, v))
    return int(np.isin(keys, edges, assume_unique=True).sum())
