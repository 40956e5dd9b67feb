"""Re-triangulating a region so that its edges follow the principal curvature directions.

Skin folds run along principal curvature directions, so a crease drawn on a mesh whose edges
follow those directions may need fewer, better placed vertices. This module changes only the
connectivity of a region, never a position: no vertex is added or moved, so the result is a
:class:`~.plan.RefinementPlan` with ``n_new_verts == 0`` that replays exactly on every head of
the base topology, like the refinement.

Curvature (:func:`shape_operators`): per vertex, the normal curvature along each edge and quad
diagonal (a quad mesh's edges alone give only two directions, too few for the fit),
``2 n.(p_j - p_i) / |p_j - p_i|^2`` (the osculating circle through both ends), is fitted in the
least-squares sense by a symmetric 2 x 2 form in the tangent plane (the shape operator; the
edge-based estimate of e.g. Rusinkiewicz 2004 reduced to edges), written as a 3 x 3 ambient
tensor and averaged over the one-ring twice to calm the noise. The normal curvature along a
tangent direction ``t`` is then ``k(t) = H + D cos 2 phi``, ``phi`` the angle from the first
principal direction, ``H`` the mean and ``D`` half the difference of the principal curvatures.

Alignment of an edge (:func:`alignment`): ``|k(t) - H| = |D| |cos 2 phi|`` with ``t`` the edge's
direction in the tangent plane of its midpoint (tensor and normal averaged from its ends): largest
for an edge along either principal direction, zero at 45 degrees, and zero where the surface is
umbilic (no preferred direction, nothing to gain).

Plan (:func:`plan_curvature_remesh`): within the given region faces (triangles and quads),

1. each quad is cut along the diagonal that aligns better (the other one when that cut would fold
   the quad or make an angle below the limit);
2. then interior edges are flipped, best gain first within a pass (edge order breaks ties), while
   the flipped edge aligns better than the edge it replaces by a margin, both new triangles keep
   the orientation of the old pair (the pair is convex), no new angle falls below
   ``min(min_angle_deg, smallest old angle of the pair)``, and the new edge is not an edge already.

An edge is never flipped when it is locked: on the region's border (the faces beyond keep their
vertices and corners), on the mesh boundary, in ``locked_edges`` (UV seams, sharp edges: the
caller lists them, :func:`corner_seams` finds where per-corner data jumps), or between faces of
different ``face_groups`` (materials). Every added corner takes the data of one base corner of the
same vertex, from the base face that held it, so UVs stay continuous across the unlocked edges;
each triangle's face data comes from the base face its first old half came from.

:func:`compose_plans` chains two plans (a remesh, then a refinement planned on its result) into
one plan over the base mesh: the same vertices, order and faces as applying them in turn.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from ..errors import MeshError
from ..mesh import corner_next, unique_edges, vertex_adjacency
from ..mesh import unit as _unit
from .plan import RefinementPlan, empty_plan
from .topology import topology_fingerprint

MIN_ANGLE_DEG = 20.0
GAIN = 1.05  # a flip must improve the alignment by 5 % (no flip-flop on near ties)
MAX_PASSES = 12
FLOOR = 0.05  # ... and by 5 % of the region's typical |D| (no flips on the noise of flat skin)


def _quad_diagonals(fv, fs):
    """Both diagonals of every quad, (2q, 2) sorted pairs."""
    c = fs[:-1][np.diff(fs) == 4]
    D = np.concatenate([np.stack([fv[c], fv[c + 2]], 1), np.stack([fv[c + 1], fv[c + 3]], 1)])
    return np.sort(D, axis=1)


def shape_operators(V, face_verts, face_starts, normals, smoothing=2):
    """Per-vertex shape operator estimates (n, 3, 3), symmetric, acting in each tangent plane.

    V (n, 3) positions; normals (n, 3) unit vertex normals; smoothing: one-ring averages applied.
    """
    V = np.asarray(V, dtype=np.float64)
    N = _unit(np.asarray(normals, dtype=np.float64))
    n = len(V)
    fv, fs = np.asarray(face_verts, np.int64), np.asarray(face_starts, np.int64)
    E = unique_edges(fv, fs)[0]
    P = np.concatenate([E, _quad_diagonals(fv, fs)])  # a quad mesh's edges alone give 2 directions
    i = np.concatenate([P[:, 0], P[:, 1]])
    j = np.concatenate([P[:, 1], P[:, 0]])
    d = V[j] - V[i]
    ni = N[i]
    kappa = 2.0 * np.einsum("ij,ij->i", ni, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    t = _unit(d - np.einsum("ij,ij->i", d, ni)[:, None] * ni)
    # a tangent frame per vertex
    helper = np.where(np.abs(N[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = _unit(np.cross(N, helper))
    t2 = np.cross(N, t1)
    x, y = np.einsum("ij,ij->i", t, t1[i]), np.einsum("ij,ij->i", t, t2[i])
    rows = np.stack([x * x, 2.0 * x * y, y * y], axis=1)  # k = a x^2 + 2 b x y + c y^2
    A = np.zeros((n, 3, 3))
    rhs = np.zeros((n, 3))
    np.add.at(A, i, rows[:, :, None] * rows[:, None, :])
    np.add.at(rhs, i, rows * kappa[:, None])
    A += 1e-9 * np.trace(A, axis1=1, axis2=2)[:, None, None] * np.eye(3) + 1e-300 * np.eye(3)
    a, b, c = np.linalg.solve(A, rhs[:, :, None])[:, :, 0].T
    S = (
        a[:, None, None] * np.einsum("ni,nj->nij", t1, t1)
        + b[:, None, None] * (np.einsum("ni,nj->nij", t1, t2) + np.einsum("ni,nj->nij", t2, t1))
        + c[:, None, None] * np.einsum("ni,nj->nij", t2, t2)
    )
    if smoothing:
        M = vertex_adjacency(n, E) + sparse.identity(n, format="csr")
        M = sparse.diags(1.0 / np.asarray(M.sum(axis=1)).reshape(-1)) @ M
        flat = S.reshape(n, 9)
        for _ in range(smoothing):
            flat = M @ flat
        S = flat.reshape(n, 3, 3)
    return S


def _tangent_frames(n_e):
    helper = np.where(np.abs(n_e[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = _unit(np.cross(n_e, helper))
    return t1, np.cross(n_e, t1)


def principal(S, n):
    """``(|D| (t,), d1 (t, 3))``: half the difference of the principal curvatures of the tensors
    ``S`` (t, 3, 3) in the tangent planes of the unit normals ``n`` (t, 3), and a principal direction."""
    t1, t2 = _tangent_frames(n)
    m11 = np.einsum("ni,nij,nj->n", t1, S, t1)
    m12 = np.einsum("ni,nij,nj->n", t1, S, t2)
    m22 = np.einsum("ni,nij,nj->n", t2, S, t2)
    theta = 0.5 * np.arctan2(2.0 * m12, m11 - m22)
    d1 = np.cos(theta)[:, None] * t1 + np.sin(theta)[:, None] * t2
    return 0.5 * np.sqrt((m11 - m22) ** 2 + 4.0 * m12 * m12), d1


def alignment(V, S, normals, a, b, reference=None):
    """Alignment (t,) of the edges ``a[i]-b[i]`` with the principal directions (see the module notes).

    reference: optional (n, 3) tangent directions (the wrinkle line's); then only the principal
    direction nearer to it counts: ``|D| cos^2`` of the edge's angle to that direction.
    """
    n_e = _unit(normals[a] + normals[b])
    S_e = 0.5 * (S[a] + S[b])
    d = V[b] - V[a]
    t = _unit(d - np.einsum("ij,ij->i", d, n_e)[:, None] * n_e)
    half_diff, d1 = principal(S_e, n_e)
    c = np.einsum("ij,ij->i", t, d1)
    if reference is None:
        return half_diff * np.abs(2.0 * c * c - 1.0)  # |D| |cos 2 phi|
    r = reference[a] + reference[b]
    r = r - np.einsum("ij,ij->i", r, n_e)[:, None] * n_e
    d2 = np.cross(n_e, d1)
    toward = np.abs(np.einsum("ij,ij->i", r, d1)) >= np.abs(np.einsum("ij,ij->i", r, d2))
    c = np.where(toward, c, np.einsum("ij,ij->i", t, d2))
    return half_diff * c * c


class _Field:
    """What the alignment of an edge is measured against: ``score(a, b)``."""

    def __init__(self, V, S, normals, reference=None):
        self.V, self.S, self.N, self.ref = V, S, normals, reference
        self.floor = 0.0

    def score(self, a, b):
        return alignment(self.V, self.S, self.N, np.asarray(a), np.asarray(b), self.ref)


def corner_seams(face_verts, face_starts, data, atol=1e-6):
    """Edges (s, 2) (sorted vertex pairs) where per-corner ``data`` (k, c) differs between the two
    faces that share the edge (a UV seam, a colour break)."""
    fv = np.asarray(face_verts, np.int64)
    nxt = corner_next(np.asarray(face_starts, np.int64))
    data = np.asarray(data, dtype=np.float64).reshape(len(fv), -1)
    a, b = fv, fv[nxt]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    # data at the lo end and at the hi end of each half-edge
    d_lo = np.where((a == lo)[:, None], data, data[nxt])
    d_hi = np.where((a == lo)[:, None], data[nxt], data)
    order = np.lexsort((hi, lo))
    key = lo[order] * (fv.max() + 1) + hi[order]
    same = np.flatnonzero(key[1:] == key[:-1])
    p, q = order[same], order[same + 1]
    jump = (np.abs(d_lo[p] - d_lo[q]).max(axis=1) > atol) | (np.abs(d_hi[p] - d_hi[q]).max(axis=1) > atol)
    return np.stack([lo[p[jump]], hi[p[jump]]], axis=1)


def _min_angle(P0, P1, P2):
    """Smallest angle (degrees) of triangles (t, 3) x3."""

    def ang(u, v):
        c = np.einsum("ij,ij->i", u, v) / np.maximum(
            np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-300
        )
        return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))

    return np.minimum(np.minimum(ang(P1 - P0, P2 - P0), ang(P0 - P1, P2 - P1)), ang(P0 - P2, P1 - P2))


def _tri_normal(P0, P1, P2):
    return np.cross(P1 - P0, P2 - P0)


class _Tris:
    """The region's triangles while they are flipped: vertices, base corners, source and base face."""

    def __init__(self, v, c, src, base):
        self.v, self.c, self.src, self.base = v, c, src, base  # (t, 3), (t, 3), (t,), (t,) -1 = changed

    def edge_map(self):
        """{(lo, hi): [triangle ids]} of the region's edges."""
        out = {}
        for t, (p, q, r) in enumerate(self.v.tolist()):
            for a, b in ((p, q), (q, r), (r, p)):
                out.setdefault((min(a, b), max(a, b)), []).append(t)
        return out


def _cut_quads(V, fv, fs, quads, field, min_angle):
    """Two triangles per quad along the better-aligned valid diagonal: (vertices (2q, 3), corners (2q, 3))."""
    c0 = fs[quads]
    C = c0[:, None] + np.arange(4)  # (q, 4) corners
    Q = fv[C]
    P = [V[Q[:, i]] for i in range(4)]
    normal = np.cross(P[2] - P[0], P[3] - P[1])  # quad normal (Newell for 4 points)
    options = ([(0, 1, 2), (0, 2, 3)], [(0, 1, 3), (1, 2, 3)])
    score, ok, angle = [], [], []
    for opt, (u, w) in zip(options, ((0, 2), (1, 3))):
        tris = [(P[i], P[j], P[k]) for i, j, k in opt]
        folds = np.all([np.einsum("ij,ij->i", _tri_normal(*t), normal) > 0 for t in tris], axis=0)
        ang = np.minimum(*[_min_angle(*t) for t in tris])
        score.append(field.score(Q[:, u], Q[:, w]))
        ok.append(folds & (ang >= min_angle))
        angle.append(ang)
    take_b = np.where(ok[0] == ok[1], score[1] > GAIN * score[0] + field.floor, ok[1])
    take_b |= ~ok[0] & ~ok[1] & (angle[1] > angle[0])
    take_b &= ~(ok[0] & ~ok[1])
    local = np.where(take_b[:, None, None], np.array(options[1]), np.array(options[0]))  # (q, 2, 3)
    rows = np.repeat(np.arange(len(quads)), 2)
    loc = local.reshape(-1, 3)
    return Q[rows[:, None], loc], C[rows[:, None], loc], int(take_b.sum())


def _region_tris(V, fv, fs, region, field, min_angle):
    sizes = fs[region + 1] - fs[region]
    bad = region[(sizes != 3) & (sizes != 4)]
    if len(bad):
        raise MeshError(
            f"face {int(bad[0])} has {int(np.diff(fs)[bad[0]])} corners: remeshing takes triangles and quads"
        )
    tri, quad = region[sizes == 3], region[sizes == 4]
    Ct = fs[tri][:, None] + np.arange(3)
    vq, cq, diag_b = _cut_quads(V, fv, fs, quad, field, min_angle)
    v = np.concatenate([fv[Ct], vq]).astype(np.int64)
    c = np.concatenate([Ct, cq]).astype(np.int64)
    src = np.concatenate([tri, np.repeat(quad, 2)]).astype(np.int64)
    base = np.concatenate([tri, np.full(2 * len(quad), -1)]).astype(np.int64)
    return _Tris(v, c, src, base), diag_b


def _locked_keys(locked_edges, face_groups, region_tris, emap):
    """Edges of the region no flip may touch, as a set of (lo, hi)."""
    locked = {k for k, ts in emap.items() if len(ts) != 2}  # region border, mesh boundary, non-manifold
    if locked_edges is not None and len(locked_edges):
        L = np.sort(np.asarray(locked_edges, dtype=np.int64).reshape(-1, 2), axis=1)
        locked |= {k for k in map(tuple, L.tolist()) if k in emap}
    if face_groups is not None:
        g = np.asarray(face_groups)[region_tris.src]
        locked |= {k for k, ts in emap.items() if len(ts) == 2 and g[ts[0]] != g[ts[1]]}
    return locked


def _flip_geometry(tris, t1, t2, a, b):
    """``(c, d, new triangles ((3,) x2 vertex ids))`` for flipping edge a-b between t1 (a->b) and t2."""
    c = next(x for x in tris.v[t1] if x != a and x != b)
    d = next(x for x in tris.v[t2] if x != a and x != b)
    return c, d, ((a, d, c), (d, b, c))


def _valid_flips(V, old1, old2, A, min_angle):
    """(f,) bool: flipping is allowed (see the module notes). old1, old2 (f, 3): the two triangles'
    vertices; A (f, 4): a, b, c, d (the new triangles are (a, d, c) and (d, b, c))."""
    a, b, c, d = (V[A[:, i]] for i in range(4))
    P1, P2 = [V[old1[:, i]] for i in range(3)], [V[old2[:, i]] for i in range(3)]
    old_n = _tri_normal(*P1) + _tri_normal(*P2)
    ok = (np.einsum("ij,ij->i", _tri_normal(a, d, c), old_n) > 0) & (
        np.einsum("ij,ij->i", _tri_normal(d, b, c), old_n) > 0
    )
    before = np.minimum(_min_angle(*P1), _min_angle(*P2))
    after = np.minimum(_min_angle(a, d, c), _min_angle(d, b, c))
    return ok & (after >= np.minimum(min_angle, before))


def _corner_of(tris, t, x):
    return int(tris.c[t][list(tris.v[t]).index(x)])


def _flip_pass(V, tris, emap, locked, mesh_edges, field, min_angle):
    """One pass of flips, best gain first; returns the number of flips."""
    cand = [k for k, ts in emap.items() if len(ts) == 2 and k not in locked]
    if not cand:
        return 0
    info = []
    for a, b in cand:
        t1, t2 = emap[(a, b)]
        row = list(tris.v[t1])
        if row[(row.index(a) + 1) % 3] != b:  # t1 must hold a -> b
            a, b = b, a
        c, d, new = _flip_geometry(tris, t1, t2, a, b)
        info.append((a, b, c, d, t1, t2, new))
    A = np.array([[i[0], i[1], i[2], i[3]] for i in info], dtype=np.int64)
    T12 = np.array([[i[4], i[5]] for i in info], dtype=np.int64)
    valid = _valid_flips(V, tris.v[T12[:, 0]], tris.v[T12[:, 1]], A, min_angle)
    old = field.score(A[:, 0], A[:, 1])
    new_score = field.score(A[:, 2], A[:, 3])
    better = new_score > GAIN * old + field.floor  # the rule the quads' cut uses too
    gain = np.where(better, new_score / np.maximum(old, 1e-300), 0.0)
    flips, touched = 0, set()
    for k in np.lexsort((np.arange(len(info)), -gain)).tolist():
        if not better[k]:
            break
        a, b, c, d, t1, t2, new = info[k]
        key = (min(c, d), max(c, d))
        if t1 in touched or t2 in touched or key in emap or key in mesh_edges:
            continue
        if not valid[k]:  # the pair is untouched in this pass: still the triangles it was checked on
            continue
        corners = [
            (_corner_of(tris, t1, a), _corner_of(tris, t2, d), _corner_of(tris, t1, c)),
            (_corner_of(tris, t2, d), _corner_of(tris, t2, b), _corner_of(tris, t1, c)),
        ]
        for t, verts, cs in zip((t1, t2), new, corners):
            tris.v[t], tris.c[t], tris.base[t] = verts, cs, -1
        del emap[(min(a, b), max(a, b))]
        emap[key] = [t1, t2]
        ad, bc = (min(a, d), max(a, d)), (min(b, c), max(b, c))
        emap[ad] = [t1 if t == t2 else t for t in emap[ad]]
        emap[bc] = [t2 if t == t1 else t for t in emap[bc]]
        touched |= {t1, t2}
        flips += 1
    return flips


def _outside_edges(fv, fs, region, near):
    """Edges of the faces outside ``region`` with both ends in the vertex mask ``near``: a set of (lo, hi)."""
    m = len(fs) - 1
    outside = np.ones(m, dtype=bool)
    outside[region] = False
    face_of = np.repeat(np.arange(m), np.diff(fs))
    a, b = fv, fv[corner_next(fs)]
    pick = outside[face_of] & near[a] & near[b]
    lo, hi = np.minimum(a[pick], b[pick]), np.maximum(a[pick], b[pick])
    return set(zip(lo.tolist(), hi.tolist()))


def plan_curvature_remesh(
    V,
    face_verts,
    face_starts,
    region,
    *,
    normals,
    S=None,
    reference=None,
    locked_edges=None,
    face_groups=None,
    min_angle_deg=MIN_ANGLE_DEG,
    max_passes=MAX_PASSES,
):
    """Plan the curvature-aligned re-triangulation of the faces ``region`` (see the module notes).

    V (n, 3); face_verts, face_starts: the mesh; region (r,) face ids (triangles and quads);
    normals (n, 3) unit vertex normals; S: :func:`shape_operators` when already computed;
    reference: optional (n, 3) tangent directions at the region's vertices (the wrinkle lines'):
    edges then follow the principal direction nearer to it (see :func:`alignment`);
    locked_edges (l, 2) vertex pairs never flipped; face_groups (m,) labels (edges between faces of
    different labels are locked); min_angle_deg: no new angle below it (nor below the smallest
    angle of the pair it replaces). Returns a :class:`RefinementPlan` with no new vertices whose
    ``stats["remesh"]`` holds the counts and the mean alignment of the region's interior edges
    before (as triangulated along the first diagonals) and after.
    """
    V = np.asarray(V, dtype=np.float64)
    fv, fs = np.asarray(face_verts, np.int64), np.asarray(face_starts, np.int64)
    N = _unit(np.asarray(normals, dtype=np.float64))
    region = np.unique(np.asarray(region, dtype=np.int64))
    if not len(region):
        return empty_plan(V, fv, fs)
    S = shape_operators(V, fv, fs, N) if S is None else S
    field = _Field(V, S, N, None if reference is None else np.asarray(reference, dtype=np.float64))
    rv = np.unique(fv[np.concatenate([np.arange(fs[f], fs[f + 1]) for f in region])])
    field.floor = FLOOR * float(np.median(principal(S[rv], N[rv])[0]))
    tris, diagonals = _region_tris(V, fv, fs, region, field, min_angle_deg)
    emap = tris.edge_map()
    locked = _locked_keys(locked_edges, face_groups, tris, emap)
    near = np.zeros(len(V), dtype=bool)
    near[tris.v.reshape(-1)] = True
    outside = _outside_edges(fv, fs, region, near)
    before = _mean_alignment(field, emap, locked)
    flips, passes = 0, 0
    while passes < max_passes:
        done = _flip_pass(V, tris, emap, locked, outside, field, min_angle_deg)
        passes += 1
        flips += done
        if not done:
            break
    return _remesh_plan(V, fv, fs, region, tris, {
        "quads_cut": int(np.sum(np.diff(fs)[region] == 4)),
        "other_diagonal": diagonals,
        "flips": flips,
        "passes": passes,
        "alignment_before": before,
        "alignment_after": _mean_alignment(field, emap, locked),
    })  # fmt: skip


def _mean_alignment(field, emap, locked):
    keys = np.array([k for k in emap if k not in locked], dtype=np.int64).reshape(-1, 2)
    return float(field.score(keys[:, 0], keys[:, 1]).mean()) if len(keys) else 0.0


def _remesh_plan(V, fv, fs, region, tris, info):
    """The :class:`RefinementPlan` of the re-triangulated region."""
    n, m, k = len(V), len(fs) - 1, len(fv)
    sizes = np.diff(fs)[region]
    kept_tri = set(tris.base[tris.base >= 0].tolist())
    removed = np.array(
        sorted(set(region[sizes == 4].tolist()) | (set(region[sizes == 3].tolist()) - kept_tri)),
        dtype=np.int64,
    )
    added = np.flatnonzero(tris.base < 0)
    corners = tris.c[added].reshape(-1)
    q = len(corners)
    cw = sparse.csr_matrix((np.ones(q), (np.arange(q), corners)), shape=(q, k))
    stats = dict(empty_plan(V[:0], np.zeros(0, np.int64), np.zeros(1, np.int64)).stats)
    stats.update(faces_removed=int(len(removed)), faces_added=int(len(added)), region_faces=int(len(region)))
    stats["remesh"] = dict(info, method="curvature")
    return RefinementPlan(
        n,
        m,
        topology_fingerprint(fv, fs),
        sparse.csr_matrix((0, n)),
        removed,
        tris.v[added].reshape(-1),
        np.arange(0, 3 * len(added) + 1, 3, dtype=np.int64),
        tris.src[added],
        cw,
        stats,
    )


def compose_plans(first, second, face_starts):
    """One plan over the base mesh equal to applying ``first`` then ``second`` (planned on its result).

    face_starts: (m + 1,) of the base mesh. The composed plan gives the same vertices (order and
    weights over base vertices), faces, face sources and corner data as the two in turn; its stats
    are the second's, with the first's under ``"first"``.
    """
    from .apply import kept_corners, kept_faces

    fs = np.asarray(face_starts, np.int64)
    n, p1 = first.n_base_verts, first.n_new_verts
    kept1 = kept_faces(first)
    mk = len(kept1)
    W1 = sparse.vstack([sparse.identity(n, format="csr"), first.vert_weights]).tocsr()  # mesh 1 over base
    # no new vertices in the first plan (a remesh): the second's weights are over the base already
    later = second.vert_weights if p1 == 0 else second.vert_weights @ W1
    W = sparse.vstack([first.vert_weights, later]).tocsr()
    r2 = np.asarray(second.removed_faces, np.int64)
    removed = np.union1d(first.removed_faces, kept1[r2[r2 < mk]]).astype(np.int64)
    keep_added1 = np.ones(len(first.face_source), dtype=bool)
    keep_added1[r2[r2 >= mk] - mk] = False
    sizes1 = np.diff(first.face_starts)
    corner_keep1 = np.repeat(keep_added1, sizes1)
    fv = np.concatenate([first.face_verts[corner_keep1], second.face_verts]).astype(np.int64)
    sizes = np.concatenate([sizes1[keep_added1], np.diff(second.face_starts)])
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    src1 = np.concatenate([kept1, first.face_source]).astype(np.int64)  # mesh 1 face -> base face
    source = np.concatenate([first.face_source[keep_added1], src1[second.face_source]]).astype(np.int64)
    kc = kept_corners(first, fs)
    k_base = first.corner_weights.shape[1]
    C1 = sparse.vstack(
        [sparse.csr_matrix((np.ones(len(kc)), (np.arange(len(kc)), kc)), shape=(len(kc), k_base)),
         first.corner_weights]
    ).tocsr()  # fmt: skip
    cw = sparse.vstack(
        [first.corner_weights[np.flatnonzero(corner_keep1)], second.corner_weights @ C1]
    ).tocsr()
    stats = dict(second.stats)
    stats["first"] = dict(first.stats)
    stats.update(
        faces_removed=int(len(removed)),
        faces_added=int(len(source)),
        vertices_added=int(p1 + second.n_new_verts),
    )
    return RefinementPlan(
        n, first.n_base_faces, first.base_fingerprint, W, removed, fv, starts, source, cw, stats
    )
