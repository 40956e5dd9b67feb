"""The tables the bisection works on: edge keys, growable columns, the faces around vertices seen.

Vertex ids are global: base vertices keep their index, new vertex ``j`` is ``n_base + j`` in
creation order. An undirected edge is the int64 key ``lo << 32 | hi`` (:func:`edge_keys`).
"""

from __future__ import annotations

import numpy as np

from ..arrays import merge_sorted, not_in_sorted, ranges, rows, sorted_places, sorted_unique, unique_inverse
from ..errors import MeshError

_SHIFT = np.int64(32)
_LOW = np.int64((1 << 32) - 1)


def edge_keys(a, b):
    """Key of the undirected edges ``(a, b)`` (int64 arrays of equal shape)."""
    return (np.minimum(a, b) << _SHIFT) | np.maximum(a, b)


def key_vertices(keys):
    """Inverse of :func:`edge_keys`: ``(lo, hi)``."""
    return keys >> _SHIFT, keys & _LOW


def lengths(P, Q):
    """Euclidean distances between rows of ``P`` and ``Q`` (..., 3), summed in a fixed order."""
    d = Q - P
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])


def face_corners(face_starts, faces):
    """Corners of ``faces`` concatenated, each corner's next corner, and its position in ``faces``."""
    starts = face_starts[faces]
    sizes = face_starts[faces + 1] - starts
    corners = ranges(starts, sizes)
    owner = np.repeat(np.arange(len(faces), dtype=np.int64), sizes)
    nxt = corners + 1
    wrap = nxt == (starts + sizes)[owner]
    nxt[wrap] = starts[owner[wrap]]
    return corners, nxt, owner


class Neighbourhood:
    """The faces around the vertices seen so far, with an edge table over those faces.

    ``vc_indptr``/``vc_corners`` (optional) is a CSR table vertex -> corners of the whole mesh
    (from :func:`.refine.prepare_refinement`), ``vc_faces`` the face of each of those corners;
    without them each :meth:`cover` call scans the corner array once (O(corners), vectorised).
    """

    def __init__(self, n, face_verts, face_starts, vc_indptr=None, vc_corners=None, vc_faces=None):
        self.n, self.fv, self.fs = n, face_verts, face_starts
        self.vc_indptr, self.vc_corners, self.vc_faces = vc_indptr, vc_corners, vc_faces
        self.covered = np.zeros(0, np.int64)  # sorted vertices whose faces are all known
        self.known = np.zeros(0, np.int64)  # sorted faces around the covered vertices
        self.edge_key = np.zeros(0, np.int64)  # one entry per (face, edge) use, sorted by key
        self.edge_face = np.zeros(0, np.int64)

    def _corners_around(self, verts):
        if self.vc_indptr is not None:
            lo = self.vc_indptr[verts]
            return self.vc_corners[ranges(lo, self.vc_indptr[verts + 1] - lo)]
        mask = np.zeros(self.n, dtype=bool)
        mask[verts] = True
        return np.flatnonzero(mask[self.fv])

    def cover(self, verts, distinct=True):
        """Make every face around the vertices ``verts`` (sorted and distinct unless ``distinct`` is False)
        known."""
        verts = not_in_sorted(verts, self.covered)
        if not distinct:
            verts = sorted_unique(verts)
        if not len(verts):
            return
        self.covered = merge_sorted(self.covered, verts)  # disjoint: the union
        if self.vc_faces is not None:  # the prepared table knows the face of every corner
            lo = self.vc_indptr[verts]
            faces = self.vc_faces[ranges(lo, self.vc_indptr[verts + 1] - lo)]
        else:
            faces = np.searchsorted(self.fs, self._corners_around(verts), side="right") - 1
        faces = not_in_sorted(sorted_unique(faces), self.known)
        if not len(faces):
            return
        self.known = merge_sorted(self.known, faces)  # disjoint: the union
        corners, nxt, owner = face_corners(self.fs, faces)
        keys = np.concatenate([self.edge_key, edge_keys(self.fv[corners], self.fv[nxt])])
        fids = np.concatenate([self.edge_face, faces[owner]])
        order = np.argsort(keys, kind="stable")
        self.edge_key, self.edge_face = keys[order], fids[order]

    def faces_of_edges(self, keys):
        """Faces using each edge in ``keys`` (endpoints covered): counts (e,) and faces, concatenated."""
        lo = np.searchsorted(self.edge_key, keys, side="left")
        counts = np.searchsorted(self.edge_key, keys, side="right") - lo
        return counts, self.edge_face[ranges(lo, counts)]


class Columns:
    """Growable columns of equal length (amortised O(1) appends); ``size`` rows are in use.

    A column given a default (``name=(row shape, dtype, default)``) may be left out of
    :meth:`append`: the appended rows then hold the default. Rows past ``size`` hold no data.
    """

    initial_rows = 16384  # np.empty: pages are only touched when rows are written

    def __init__(self, **spec):  # name -> (row shape, dtype) or (row shape, dtype, default)
        self._spec = {name: (s[0], s[1], s[2] if len(s) > 2 else None) for name, s in spec.items()}
        self._defaults = [(name, s[2]) for name, s in self._spec.items() if s[2] is not None]
        self.size = 0
        for name, (shape, dtype, _) in self._spec.items():
            setattr(self, name, np.empty((self.initial_rows,) + shape, dtype))

    def append(self, **values):
        """Append rows (values for every column without a default; a tuple of (k,) arrays fills the
        columns of a 2-D one); returns their indices."""
        first_value = next(iter(values.values()))
        k = len(first_value[0] if isinstance(first_value, tuple) else first_value)
        start, need = self.size, self.size + k
        cap = len(getattr(self, next(iter(self._spec))))
        if need > cap:
            cap = max(need, 4 * cap)  # few regrowths: each copies every column
            for name in self._spec:
                old = getattr(self, name)
                grown = np.empty((cap,) + old.shape[1:], old.dtype)  # pages are touched only when written
                grown[:start] = old[:start]
                setattr(self, name, grown)
        for name, value in values.items():
            if isinstance(value, tuple):  # column by column: no stacked copy
                column = getattr(self, name)
                for c, part in enumerate(value):
                    column[start:need, c] = part
            else:
                getattr(self, name)[start:need] = value
        for name, default in self._defaults:
            if name not in values:
                getattr(self, name)[start:need] = default
        self.size = need
        return np.arange(start, need, dtype=np.int64)

    def view(self, name):
        return getattr(self, name)[: self.size]

    def widen(self, name, width, fill):
        """Widen the 2-D or 3-D column ``name`` to ``width`` entries per row; new entries hold ``fill``."""
        old = getattr(self, name)
        grown = np.empty((len(old), width) + old.shape[2:], old.dtype)
        grown[: self.size, : old.shape[1]] = old[: self.size]
        grown[: self.size, old.shape[1] :] = fill
        setattr(self, name, grown)
        shape, dtype, default = self._spec[name]
        self._spec[name] = ((width,) + shape[1:], dtype, default)


class EdgeTable(Columns):
    """The bisection's edges: ``v`` (lo, hi), ``tri`` (up to two triangles, -1 = none), ``len``,
    ``tgt``, ``key``, ``alive`` (not yet halved), ``base`` (an edge of a base face, not a quad
    diagonal or a half), ``checked`` (its faces in the base mesh were looked up), ``marked``; and
    the sorted keys and ids of the base edges met so far."""

    def __init__(self):
        i64 = np.int64
        super().__init__(
            v=((2,), i64),
            tri=((2,), i64, -1),
            len=((), float),
            tgt=((), float),
            key=((), i64),
            alive=((), bool, True),
            base=((), bool, False),
            checked=((), bool, False),
            marked=((), bool, False),
        )
        self.base_keys, self.base_ids = np.zeros(0, i64), np.zeros(0, i64)  # sorted, base edges so far

    def add_base_edges(self, V, target, lo, hi, n_diagonals):
        """Append the edges ``(lo, hi)`` (lo < hi) between base vertices, the first ``n_diagonals`` of
        them quad diagonals, the others edges of the base mesh; returns their ids."""
        base = np.ones(len(lo), bool)
        base[:n_diagonals] = False
        return self.append(
            v=(lo, hi),
            len=lengths(rows(V, lo), rows(V, hi)),
            tgt=np.minimum(target[lo], target[hi]),
            key=(lo << _SHIFT) | hi,
            base=base,
        )  # tri -1, alive, not checked nor marked: the defaults

    def base_edge_ids(self, V, target, keys, diag_lo, diag_hi):
        """Ids of the base edges with ``keys`` and of new quad diagonals ``(diag_lo, diag_hi)``.

        Base edges met for the first time are appended after the diagonals (in key order).
        Returns ``(ids of keys, ids of the diagonals)``.
        """
        at, known = sorted_places(self.base_keys, keys)
        ids = np.empty(len(keys), np.int64)
        ids[known] = self.base_ids[at[known]]
        fresh, inv = unique_inverse(keys[~known])
        fresh_lo, fresh_hi = key_vertices(fresh)
        n_diag = len(diag_lo)
        new_ids = self.add_base_edges(
            V, target, np.concatenate([diag_lo, fresh_lo]), np.concatenate([diag_hi, fresh_hi]), n_diag
        )
        fresh_ids = new_ids[n_diag:]
        ids[~known] = fresh_ids[inv.reshape(-1)]
        all_keys = np.concatenate([self.base_keys, fresh])
        order = np.argsort(all_keys, kind="stable")  # two sorted runs of distinct keys
        self.base_keys, self.base_ids = all_keys[order], np.concatenate([self.base_ids, fresh_ids])[order]
        return ids, new_ids[:n_diag]

    def attach(self, edges, tris):
        """Record that triangles ``tris`` use ``edges`` (pairs in a deterministic order)."""
        # a stable sort; ids below 2**16 let numpy use its radix sort
        order = np.argsort(edges.astype(np.uint16) if self.size <= 1 << 16 else edges, kind="stable")
        edges, tris = edges[order], tris[order]
        # each entry's rank among the entries of its edge (they are adjacent now)
        place = np.arange(len(edges))
        run_start = np.empty(len(edges), np.int64)
        if len(edges):
            run_start[0] = 0
            np.maximum.accumulate(np.where(edges[1:] != edges[:-1], place[1:], 0), out=run_start[1:])
        tri = self.tri.reshape(-1)  # flat (2 cap,) view
        slot = (tri[2 * edges] >= 0).astype(np.int64) + (tri[2 * edges + 1] >= 0) + place - run_start
        if np.any(slot > 1):
            lo, hi = self.v[edges[np.argmax(slot > 1)]]
            raise MeshError(
                f"edge {lo}-{hi} is used by more than two faces (non-manifold) where the mesh must be refined"
            )
        tri[2 * edges + slot] = tris

    def mark(self, edges):
        """The distinct unmarked edges among ``edges``, ascending (as ``np.unique``), now marked."""
        E = self
        seen = np.zeros(E.size, bool)
        seen[edges] = True
        np.greater(seen, E.view("marked"), out=seen)  # seen and not marked
        fresh = np.flatnonzero(seen)
        E.marked[fresh] = True
        return fresh
