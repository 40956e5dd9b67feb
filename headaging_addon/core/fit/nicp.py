"""Optimal-step non-rigid ICP of the template onto a head (Amberg, Romdhani, Vetter, CVPR 2007).

Every template vertex ``i`` gets its own affine map ``X_i`` (4 x 3): the deformed vertex is
``[v_i, 1] @ X_i``. For a stiffness ``alpha`` the unknowns ``X`` (4n x 3) minimise

    sum over edges (i, j) of (alpha^2 + e_ij) |G (X_i - X_j)|^2   (stiffness, G = diag(1, 1, 1, gamma);
                                                                   e_ij 0 unless ``extra_stiffness``)
  + sum over vertices of w_i |[v_i, 1] X_i - u_i|^2             (data: u_i the closest target point)
  + beta^2 * sum over seeds of |[v_l, 1] X_l - s_l|^2           (landmark seeds)

in closed form: one sparse linear system (the normal equations
``(alpha^2 kron(L, G^2) + B) X = D^T W U``, ``L`` the graph Laplacian of the template's edges,
``B`` block diagonal with ``w_i d_i d_i^T``). Correspondences are found again and the system is
solved again until the vertices move less than ``eps``; then the stiffness drops to the next
value of the schedule (coarse, almost rigid moves first; local detail last).

Correspondences: the closest target vertex, projected onto its tangent plane. A pair is
dropped when it is farther than the stage's distance limit, when the normals disagree by more
than 60 degrees, or when the target vertex is on an open boundary (Amberg's rules). Here a
dropped pair is not removed from the matrix: its target becomes the vertex's current position
(a proximal step: the vertex follows its neighbours through the stiffness term, and is held only
by where it already is). So the matrix depends on the stiffness alone and is factorised once per
stage (``reuse=True``); every iteration within the stage is a pair of triangular solves.
``reuse=False`` rebuilds and factorises every iteration (the baseline in ``bench/bench_fit.py``).

Units: the template frame, centred decimetres of a real head (the target is mapped into it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.sparse import linalg as sla
from scipy.spatial import cKDTree

from .. import mesh as _mesh

#: (alpha, distance limit in template units = dm); beta follows alpha (seeds matter less late)
SCHEDULE = ((50.0, 0.30), (15.0, 0.20), (5.0, 0.15), (1.5, 0.12), (0.4, 0.10))
COS_NORMAL = np.cos(np.radians(60.0))


@dataclass
class NicpResult:
    V: np.ndarray  # (n, 3) deformed template (template frame)
    matched: np.ndarray  # (n,) bool, kept pair in the last iteration
    distance: np.ndarray  # (n,) distance to the correspondence in the last iteration
    stages: list = field(default_factory=list)  # per stage: alpha, iterations, moved, matched
    converged: bool = True
    last_motion: np.ndarray | None = None  # (n,) motion over the last stage
    last_step: np.ndarray | None = None  # (n,) motion in the last iteration
    paired: np.ndarray | None = None  # (n,) bool, a pair found at the end whatever the vertex's weight


def _laplacian(n, edges, weights=None):
    """(n, n) graph Laplacian of the undirected ``edges`` (e, 2), each edge weighted by
    ``weights`` (e,) (default 1)."""
    e = len(edges)
    M = sparse.csr_matrix(
        (np.tile([1.0, -1.0], e), (np.repeat(np.arange(e), 2), edges.ravel())), shape=(e, n)
    )
    return (M.T @ sparse.diags(np.ones(e) if weights is None else weights) @ M).tocsr()


def _stiffness(n, edges, gamma, weights=None):
    G2 = sparse.diags([1.0, 1.0, 1.0, gamma * gamma])
    return sparse.kron(_laplacian(n, edges, weights), G2, format="csc")


def _block_diag(d, w):
    """Sparse (4n, 4n) block diagonal of ``w_i d_i d_i^T``."""
    n = len(d)
    blocks = w[:, None, None] * d[:, :, None] * d[:, None, :]
    rows = (4 * np.arange(n))[:, None, None] + np.arange(4)[None, :, None] + np.zeros((1, 1, 4), int)
    cols = (4 * np.arange(n))[:, None, None] + np.arange(4)[None, None, :] + np.zeros((1, 4, 1), int)
    return sparse.csc_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(4 * n, 4 * n))


def _rhs(d, w, U):
    """``D^T W U`` (4n, 3) for per-vertex weights ``w`` and targets ``U`` (n, 3)."""
    return ((w[:, None, None] * d[:, :, None]) * U[:, None, :]).reshape(-1, 3)


def correspondences(target, P, normals, tau, lam=0.0, kappa=0.0, cos_normal=COS_NORMAL):
    """Target points for the template vertices ``P`` (n, 3): ``(U (n, 3), dist (n,), ok (n,))``.

    The matching target vertex ``q`` is the nearest in position and normal together (distance
    ``|P - q|^2 + lam^2 |n_P - n_q|^2``, so a vertex on a curved feature finds the same part of
    the feature, which pulls along the surface too); ``U`` is the closest point to ``P`` on the
    triangles around ``q``, moved by ``kappa`` of the way to ``q`` itself (0: no pull along the
    surface beyond the 1-ring; 1: point-to-vertex, which jitters by the target's edge length).
    ``kappa`` and ``cos_normal`` are scalars or per template vertex (n,). ``ok`` is False for pairs
    farther than ``tau``, with normals whose cosine is below ``cos_normal`` (default: more than 60
    degrees apart), or ending on the target's boundary.
    """
    if lam > 0:
        key = ("tree6", lam)
        if key not in target.cache:
            target.cache[key] = cKDTree(np.hstack([target.V, lam * target.normals]))
        _, q = target.cache[key].query(np.hstack([P, lam * normals]))
    else:
        _, q = target.tree.query(P)
    kappa = np.asarray(kappa, dtype=np.float64)
    if np.all(kappa >= 1.0):
        U = target.V[q].copy()
    else:
        U, _ = target.closest_on_rings(P, q)
        U += (kappa[:, None] if kappa.ndim else kappa) * (target.V[q] - U)
    dist = np.linalg.norm(P - U, axis=1)
    agree = np.einsum("ij,ij->i", normals, target.normals[q]) > cos_normal
    ok = (dist < tau) & agree & ~target.boundary[q]
    return U, dist, ok


def register(
    template,
    target,
    seeds=None,
    schedule=SCHEDULE,
    gamma=1.0,
    beta=1.0,
    eps=5e-4,
    max_iterations=6,
    min_iterations=1,
    reuse=True,
    symmetric=True,
    lam=0.05,
    kappa=1.0,
    cos_normal=COS_NORMAL,
    extra_stiffness=None,
):
    """Deform ``template`` (:class:`.Template`) onto ``target`` (a :class:`.TargetSurface`
    already in the template frame). ``seeds``: ``{vertex index: (3,) target point}``.

    Returns :class:`NicpResult`. ``eps``: stop a stage when 90 % of the vertices moved less than this
    (template units, 5e-4 dm = 0.05 mm) in an iteration, after ``min_iterations`` at least (an int,
    or one per stage); ``max_iterations`` per stage (``min_iterations = max_iterations``: a stage runs as many
    iterations whatever the head, so a part still moving when most have settled, such as an ear
    rim, does not stop wherever a change elsewhere happens to end the stage).
    ``symmetric``: add the target-to-template pairs (:func:`_pull_back`); ``lam``, ``kappa``: see
    :func:`correspondences` (``kappa`` and ``cos_normal`` may be per vertex (n,); a vertex with
    ``kappa`` 0 gets target-to-template pulls across the skin only). ``extra_stiffness`` (n,): a
    squared stiffness added to every stage's ``alpha^2`` on the edges at each vertex (an edge
    takes the larger of its two ends'), for regions that must stay stiffer than the schedule's
    end. ``reuse=False``: Amberg's weights (a factorisation per iteration).
    """
    n = template.n
    d = np.hstack([template.V, np.ones((n, 1))])
    w = template.weights.copy()
    E = template.edges
    K = _stiffness(n, E, gamma)
    K_extra = None
    if extra_stiffness is not None:
        K_extra = _stiffness(n, E, gamma, np.maximum(extra_stiffness[E[:, 0]], extra_stiffness[E[:, 1]]))
    seed_idx = np.array(sorted(seeds), dtype=np.int64) if seeds else np.zeros(0, np.int64)
    seed_pos = np.array([seeds[i] for i in seed_idx], dtype=np.float64).reshape(-1, 3)
    P = template.V.copy()
    result = NicpResult(V=P, matched=np.zeros(n, bool), distance=np.zeros(n))
    start_of_stage, moved = P.copy(), np.inf
    order = _block_order(template)
    pairing = {"symmetric": symmetric, "lam": lam, "kappa": kappa, "cos_normal": cos_normal}
    options = dict(pairing, eps=eps, max_iterations=max_iterations)
    minimum = np.broadcast_to(np.asarray(min_iterations, dtype=np.int64), (len(schedule),))
    for stage, (alpha, tau) in enumerate(schedule):
        options["min_iterations"] = int(minimum[stage])
        Ks = K if K_extra is None else K + K_extra / (alpha * alpha)
        b2 = (10.0 * beta * alpha / schedule[0][0]) ** 2 if len(seed_idx) else 0.0
        seed_rhs = _seed_rhs(d, seed_idx, seed_pos, b2, n) if len(seed_idx) else 0.0
        wb = w.copy()
        wb[seed_idx] += b2

        def system(ok, U, alpha=alpha, wb=wb, seed_rhs=seed_rhs, Ks=Ks):
            """(factorised matrix, rhs) with Amberg's weights: a dropped pair has weight 0."""
            wk = np.where(ok, w, 0.0)
            A = alpha * alpha * Ks + _block_diag(d, wk + (wb - w))
            return _Factor(A, order), _rhs(d, wk, U) + seed_rhs

        lu = _Factor(alpha * alpha * Ks + _block_diag(d, wb), order) if reuse else None
        start_of_stage = P.copy()
        P, moved, its, ok, last_step = _stage(
            template, target, P, d, w, tau, lu, seed_rhs, None if reuse else system, **options
        )
        result.stages.append(
            {"alpha": alpha, "iterations": its, "moved": moved, "matched": float(ok[w > 0].mean())}
        )
    result.converged = moved < eps * 20
    N = _mesh.vertex_normals(P, template.face_verts, template.face_starts)
    U, dist, ok = correspondences(target, P, N, schedule[-1][1])
    result.V, result.matched, result.distance, result.paired = P, ok & (w > 0), dist, ok
    result.last_motion = np.linalg.norm(P - start_of_stage, axis=1)
    result.last_step = last_step
    return result


def _stage(
    template,
    target,
    P,
    d,
    w,
    tau,
    lu,
    seed_rhs,
    system,
    symmetric,
    lam,
    kappa,
    cos_normal,
    eps,
    max_iterations,
    min_iterations=1,
):
    """Iterate one stiffness: correspondences, solve, until 90 % of the vertices move < ``eps``
    (after ``min_iterations``) or ``max_iterations``.

    ``lu``: the stage's factorisation (proximal targets for dropped pairs), or None with
    ``system(ok, U) -> (factorisation, rhs)`` to factorise every iteration. Returns ``(P, moved,
    iterations, ok, last_step)``.
    """
    n = len(P)
    moved, its = np.inf, 0
    while its < max_iterations and (moved >= eps or its < min_iterations):
        its += 1
        N = _mesh.vertex_normals(P, template.face_verts, template.face_starts)
        U, dist, ok = correspondences(target, P, N, tau, lam, kappa, cos_normal)
        ok &= w > 0
        U[~ok] = P[~ok]
        if symmetric:
            U, ok = _pull_back(target, P, N, U, ok, tau, w, np.asarray(kappa) == 0, cos_normal)
        if system is None:
            X = lu.solve(_rhs(d, w, U) + seed_rhs)
        else:
            lu_now, rhs = system(ok, U)
            X = lu_now.solve(rhs)
        P_new = np.einsum("ij,ijk->ik", d, X.reshape(n, 4, 3))
        last_step = np.linalg.norm(P_new - P, axis=1)
        moved = float(np.quantile(last_step, 0.9))
        P = P_new
    return P, moved, its, ok, last_step


def _pull_back(target, P, N, U, ok, tau, w, across=False, cos_normal=COS_NORMAL, samples=6000):
    """Add the target-to-template pairs: every (sampled) target vertex near the template pulls
    its closest template vertex; a vertex's target becomes the mean of its own closest point
    and the target points that chose it (the weight stays: the matrix does not change).
    ``across``: each target point pulls only along the template vertex's normal (onto the
    vertex's tangent plane), so the pairs close gaps without sliding vertices along the skin
    toward the centres of the target areas that chose them (a scalar or per template vertex);
    ``cos_normal``: the least cosine between the normals of a pair (scalar or per vertex)."""
    Vt = target.V
    step = max(1, len(Vt) // samples)
    S, Sn = Vt[::step], target.normals[::step]
    dist, j = cKDTree(P).query(S, distance_upper_bound=tau)
    keep = np.isfinite(dist) & ~target.boundary[::step]
    j, S, Sn = j[keep], S[keep], Sn[keep]
    cos_min = np.broadcast_to(np.asarray(cos_normal, dtype=np.float64), (len(P),))[j]
    keep = (np.einsum("ij,ij->i", N[j], Sn) > cos_min) & (w[j] > 0)
    j, S = j[keep], S[keep]
    across = np.broadcast_to(np.asarray(across, dtype=bool), (len(P),))[j]
    if across.any():
        S[across] = (P[j] + np.einsum("ij,ij->i", S - P[j], N[j])[:, None] * N[j])[across]
    n = len(P)
    count = np.bincount(j, minlength=n).astype(np.float64)
    total = np.stack([np.bincount(j, S[:, c], minlength=n) for c in range(3)], axis=1)
    base = np.where(ok, 1.0, 0.0)
    has = (count + base) > 0
    U = U.copy()
    U[has] = (U[has] * base[has, None] + total[has]) / (count[has] + base[has])[:, None]
    return U, ok | (count > 0)


class _Factor:
    """Sparse LU of a symmetric positive definite (4n, 4n) matrix in a given symmetric order
    (no pivoting); ``solve(b)`` for ``b`` (4n, k)."""

    def __init__(self, A, order):
        self.order = order
        A = sparse.csc_matrix(A)[order][:, order].tocsc()
        self.lu = sla.splu(A, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})

    def solve(self, b):
        out = np.empty_like(b)
        out[self.order] = self.lu.solve(np.ascontiguousarray(b[self.order]))
        return out


_ORDERS = {}


def _block_order(template):
    """A fill-reducing order of the (4n, 4n) systems: a minimum degree order of the template's
    vertex graph (SuperLU's, on the graph's n x n pattern), each vertex's four unknowns kept
    together. Found once per template (the systems of every stage share the pattern)."""
    key = id(template.edges)
    if key not in _ORDERS or _ORDERS[key][0] is not template.edges:
        n, E = template.n, template.edges
        G = (_laplacian(n, E) + sparse.eye(n)).tocsc()  # SPD, the pattern of the systems' blocks
        lu = sla.splu(G, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        vertex_order = np.argsort(lu.perm_c)
        _ORDERS[key] = (E, (4 * vertex_order[:, None] + np.arange(4)).ravel())
    return _ORDERS[key][1]


def _seed_rhs(d, seed_idx, seed_pos, weight, n):
    out = np.zeros((n, 4, 3))
    np.add.at(out, seed_idx, weight * d[seed_idx][:, :, None] * seed_pos[:, None, :])
    return out.reshape(-1, 3)
