"""Polygon meshes as plain arrays.

A mesh is ``V`` (n, 3) float vertex positions plus its faces in the compact form Blender
itself uses: ``face_verts`` (k,) int, the vertex of every face corner, face after face, and
``face_starts`` (m + 1,) int, where face ``i`` owns corners ``face_starts[i]:face_starts[i+1]``.
Triangle and quad meshes given as ``F`` (m, 3) or (m, 4) convert with :func:`faces_from_array`.

Functions take arrays and return arrays; nothing here keeps state.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from .errors import MeshError


def faces_from_array(F):
    """Return ``(face_verts, face_starts)`` for a uniform face array ``F`` (m, s)."""
    F = np.asarray(F, dtype=np.int64)
    if F.ndim != 2 or F.shape[1] < 3:
        raise MeshError(f"faces must be an (m, 3) or (m, 4) array, got shape {F.shape}")
    m, s = F.shape
    return F.reshape(-1).copy(), np.arange(0, m * s + 1, s, dtype=np.int64)


def faces_from_lists(faces):
    """Return ``(face_verts, face_starts)`` for a sequence of vertex-index sequences."""
    sizes = np.fromiter((len(f) for f in faces), dtype=np.int64, count=len(faces))
    starts = np.zeros(len(faces) + 1, dtype=np.int64)
    np.cumsum(sizes, out=starts[1:])
    verts = np.fromiter((v for f in faces for v in f), dtype=np.int64, count=int(starts[-1]))
    return verts, starts


def face_sizes(face_starts):
    """Number of corners of every face, (m,)."""
    return np.diff(np.asarray(face_starts, dtype=np.int64))


def corner_next(face_starts):
    """For every corner, the index of the next corner around its face (k,)."""
    face_starts = np.asarray(face_starts, dtype=np.int64)
    k = int(face_starts[-1])
    nxt = np.arange(1, k + 1, dtype=np.int64)
    ends = face_starts[1:] - 1
    nxt[ends] = face_starts[:-1]
    return nxt


def corner_face(face_starts):
    """For every corner, the face it belongs to (k,)."""
    sizes = face_sizes(face_starts)
    return np.repeat(np.arange(len(sizes), dtype=np.int64), sizes)


def half_edges(face_verts, face_starts):
    """Directed edges ``(a, b)`` of every face corner in winding order, (k, 2)."""
    face_verts = np.asarray(face_verts, dtype=np.int64)
    return np.stack([face_verts, face_verts[corner_next(face_starts)]], axis=1)


def unique_edges(face_verts, face_starts):
    """Undirected edges and their face counts.

    Returns
    -------
    E : (e, 2) int64, each row sorted (low, high), rows sorted lexicographically.
    corner_edge : (k,) int64, the edge of every corner's outgoing half-edge.
    edge_faces : (e,) int64, how many face corners use each edge (1 boundary, 2 manifold).
    """
    he = np.sort(half_edges(face_verts, face_starts), axis=1)
    E, corner_edge, counts = np.unique(he, axis=0, return_inverse=True, return_counts=True)
    return E, corner_edge.reshape(-1), counts


def triangulate(face_verts, face_starts):
    """Fan-triangulate every face. Returns ``T`` (t, 3) and ``tri_face`` (t,), the source face."""
    face_verts = np.asarray(face_verts, dtype=np.int64)
    face_starts = np.asarray(face_starts, dtype=np.int64)
    sizes = face_sizes(face_starts)
    ntri = np.maximum(sizes - 2, 0)
    tri_face = np.repeat(np.arange(len(sizes), dtype=np.int64), ntri)
    # j-th triangle of a face uses corners 0, j+1, j+2
    first = np.repeat(face_starts[:-1], ntri)
    offsets = np.arange(len(tri_face), dtype=np.int64) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    T = np.stack(
        [face_verts[first], face_verts[first + offsets + 1], face_verts[first + offsets + 2]],
        axis=1,
    )
    return T, tri_face


def vertex_adjacency(n, E, weights=None):
    """Symmetric sparse (n, n) CSR adjacency of the edges ``E`` (e, 2).

    With ``weights`` (e,) the entries are those weights (edge lengths, say); otherwise 1.
    """
    E = np.asarray(E, dtype=np.int64)
    w = np.ones(len(E)) if weights is None else np.asarray(weights, dtype=np.float64)
    rows = np.concatenate([E[:, 0], E[:, 1]])
    cols = np.concatenate([E[:, 1], E[:, 0]])
    return sparse.csr_matrix((np.concatenate([w, w]), (rows, cols)), shape=(n, n))


def edge_lengths(V, E):
    """Euclidean length of every edge, (e,)."""
    V = np.asarray(V, dtype=np.float64)
    return np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)


def cross_columns(a, b):
    """Cross products of vectors stored coordinate first: ``a``, ``b`` (3, ...) arrays or lists of
    three arrays (x, y, z) -> tuple of three arrays.

    The one formula for every cross product in the core (``a1 b2 - a2 b1``, ...; the same
    products and differences as ``np.cross``, so the same bits), for the coordinate-first layout
    the core prefers on short arrays, where row-wise (k, 3) operations cost several times more.
    """
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def newell_sums(A, B, first):
    """Newell's sums per face: twice the vector area of each face, coordinate first (3 arrays of (m,)).

    A, B: coordinate-first corner positions (3 arrays of (k,)) of every corner and of the next
    corner of its face, corners face by face; first: (m,) index of each face's first corner.
    """
    return [np.add.reduceat(c, first) for c in cross_columns(A, B)]


def face_normals(V, face_verts, face_starts, normalize=True):
    """Per-face normals by Newell's method (robust for non-planar quads), (m, 3) float64.

    Unit length with ``normalize``, else the vector area of the face (its length is the area).
    """
    V = np.asarray(V, dtype=np.float64)
    fv = np.asarray(face_verts, dtype=np.int64)
    a, b = V[fv], V[fv[corner_next(face_starts)]]
    starts = np.asarray(face_starts, dtype=np.int64)[:-1]
    if not len(starts):
        return np.zeros((0, 3))
    N = 0.5 * np.stack(newell_sums(a.T, b.T, starts), axis=1)
    if normalize:
        norm = np.linalg.norm(N, axis=1, keepdims=True)
        N = N / np.where(norm > 0, norm, 1.0)
    return N


def unit(X):
    """``X`` (..., 3) scaled to unit length along its last axis; zero vectors stay zero."""
    X = np.asarray(X, dtype=np.float64)
    norm = np.linalg.norm(X, axis=-1, keepdims=True)
    return X / np.where(norm > 0, norm, 1.0)


def _face_area_vectors(V, fv, fs):
    """Twice the vector area of every face (m, 3): for an all-quad mesh the cross product of the
    two diagonals, else Newell's sum (equal in exact arithmetic, not in their rounding)."""
    cols = [np.ascontiguousarray(V[:, i]) for i in range(3)]
    if np.all(np.diff(fs) == 4):
        q = fv.reshape(-1, 4)
        d1 = [c[q[:, 2]] - c[q[:, 0]] for c in cols]
        d2 = [c[q[:, 3]] - c[q[:, 1]] for c in cols]
        return np.stack(cross_columns(d1, d2), axis=1)
    a = [c[fv] for c in cols]
    b = [c[corner_next(fs)] for c in a]
    return np.stack(newell_sums(a, b, fs[:-1]), axis=1)


def vertex_normals(V, face_verts, face_starts):
    """Area-weighted unit vertex normals (n, 3) float64: the vector areas of the faces around each
    vertex, summed (corner by corner, in corner order) and normalised. Isolated vertices get zeros.

    The one vertex-normal formula of the add-on: ``SurfaceMesh.normals`` (wrinkle paths, bands and
    their displacement) and a replay's normals on a derived head are this, bit for bit (the
    wrinkle plans' reference results were made with the diagonal form for quads).
    """
    V = np.asarray(V, dtype=np.float64)
    fv = np.asarray(face_verts, dtype=np.int64)
    fs = np.asarray(face_starts, dtype=np.int64)
    per_corner = np.repeat(_face_area_vectors(V, fv, fs), np.diff(fs), axis=0)
    # one bincount per axis: an order of magnitude faster than np.add.at
    N = np.stack([np.bincount(fv, per_corner[:, k], minlength=len(V)) for k in range(3)], axis=1)
    norm = np.sqrt(np.einsum("ij,ij->i", N, N))[:, None]
    N /= np.where(norm > 0, norm, 1.0)
    return N


def connected_components(n, E):
    """Label of the connected part of every vertex (n,) and the number of parts."""
    from scipy.sparse.csgraph import connected_components as _cc

    count, labels = _cc(vertex_adjacency(n, E), directed=False)
    return labels, count


def check_faces(n, face_verts, face_starts):
    """Raise :class:`MeshError` unless the face arrays are consistent with ``n`` vertices."""
    face_verts = np.asarray(face_verts)
    face_starts = np.asarray(face_starts)
    if face_starts.ndim != 1 or len(face_starts) < 1 or face_starts[0] != 0:
        raise MeshError("face_starts must be a 1-D array starting at 0")
    if face_starts[-1] != len(face_verts):
        raise MeshError(f"face_starts ends at {face_starts[-1]} but there are {len(face_verts)} face corners")
    if np.any(np.diff(face_starts) < 3):
        raise MeshError("every face needs at least 3 corners")
    if len(face_verts) and (face_verts.min() < 0 or face_verts.max() >= n):
        raise MeshError(f"face corners refer to vertices outside 0..{n - 1}")
