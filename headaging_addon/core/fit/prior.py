"""A linear shape prior of the hm08 head, fitted together with the pose before the non-rigid ICP.

The template's shape is ``V + sum_k c_k D_k``: ``D_k`` (4280, 3) are deformation modes of the
hm08 head in the template's frame (decimetres), ``c`` their weights. :func:`fit_prior` finds the
similarity and ``c`` together by Gauss-Newton steps of a point-to-plane ICP (pairs found again
each step: closest target vertex, its tangent plane, the closest 80 %; a small ridge on ``c``),
then the *late* modes alone with the pose and the other weights held and a stronger ridge
(:data:`LATE_RIDGE`; the age mode: it fits what the ethnic keys and the pose leave).
Point to plane counts only the distance across the skin, so the shape, not the pairing, decides
where a template vertex lies along it. The non-rigid ICP (:mod:`.nicp`) then starts from that
shape, and its stiffness holds the deformation near it instead of near the bare template.

``hm08_prior.npz`` (beside this module, CC0, made by ``tools/make_fit_test_heads.py prior``):
``modes`` (K, 4280, 3) float32 decimetres, their ``names`` and ``age_weight`` (4280,). The
shipped keys are MPFB2's twelve ethnic macro keys (ethnicity x gender, young and old), each with
its own rigid and scale part relative to the bare head taken off. The fit weighs the young keys
and one age mode (:meth:`ShapePrior.basis`): the mean change from young to old over the pairs
present, outside the face (``age_weight``). MakeHuman's old keys disagree with each other on the
face (the brow, the glabella slides along the skin), which point-to-plane pairs cannot see, so
there the age mode is 0.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np

from . import align as _align

PRIOR_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "hm08_prior.npz")
#: ridge on ``c`` relative to the mean diagonal of the normal equations
RIDGE = 1e-3
#: most Gauss-Newton steps per stage (it stops earlier once a step is below 1e-5)
ITERATIONS = 12
#: ridge of the late stage (the age mode alone): it shrinks the age weight, which MakeHuman's old
#: keys, disagreeing with each other around the ears, do not pin down well
LATE_RIDGE = 1.0
#: the name of the age mode (:meth:`ShapePrior.basis`)
AGE = "age"


@dataclass(frozen=True, eq=False)
class ShapePrior:
    """MPFB2 macro keys on the hm08 head and how the fit uses them (:meth:`basis`)."""

    names: tuple  # (K,) key names, ``$md-$<ethnicity>-$<gender>-$<yn|ol>``
    modes: np.ndarray  # (K, n, 3) float64 each key minus Basis, template units (dm)
    age_weight: np.ndarray | None = None  # (n,) 0..1: where the age mode acts (None: no age mode)

    def without(self, *names):
        """The prior without the keys named (unknown names are an error)."""
        unknown = sorted(set(names) - set(self.names))
        if unknown:
            raise KeyError(f"no prior mode(s) {', '.join(unknown)}")
        keep = [k for k, n in enumerate(self.names) if n not in names]
        return ShapePrior(
            names=tuple(self.names[k] for k in keep), modes=self.modes[keep], age_weight=self.age_weight
        )

    def basis(self):
        """The modes the fit weighs: ``(names (M,), modes (M, n, 3), late (M,) bool)``. Every young
        key as it is, then one ``age`` mode (late): :attr:`age_weight` times the mean change from
        young to old over the ethnicity-gender pairs whose two keys are both present (none
        without such a pair). Old keys are used only through it."""
        young = [k for k, n in enumerate(self.names) if n.endswith("-$yn")]
        index = {n: k for k, n in enumerate(self.names)}
        pairs = [(k, index[self.names[k][:-3] + "$ol"]) for k in young if self.names[k][:-3] + "$ol" in index]
        names = [self.names[k] for k in young]
        modes = [self.modes[k] for k in young]
        if pairs and self.age_weight is not None:
            age = np.mean([self.modes[o] - self.modes[y] for y, o in pairs], axis=0)
            names.append(AGE)
            modes.append(self.age_weight[:, None] * age)
        late = np.array([n == AGE for n in names], dtype=bool)
        return tuple(names), np.array(modes).reshape(len(names), *self.modes.shape[1:]), late


@functools.lru_cache(maxsize=1)
def load_prior(path=PRIOR_PATH):
    """The shipped :class:`ShapePrior` (read once per process)."""
    with np.load(path) as data:
        modes = data["modes"].astype(np.float64)
        names = tuple(str(n) for n in data["names"])
        age_weight = data["age_weight"].astype(np.float64)
    modes.flags.writeable = False
    age_weight.flags.writeable = False
    return ShapePrior(names=names, modes=modes, age_weight=age_weight)


@dataclass(frozen=True)
class PriorFit:
    similarity: _align.Similarity  # template frame -> object space
    V: np.ndarray  # (n, 3) the template shaped by the prior (template frame)
    coefficients: dict  # mode name -> weight
    iterations: int
    score: float  # trimmed mean distance to the target's tangent planes (template units)
    used: bool = True  # False: the prior fitted worse than the start, which is returned


def fit_prior(
    template,
    target,
    sim,
    prior,
    seeds=None,
    samples=3000,
    iterations=ITERATIONS,
    ridge=RIDGE,
    late_ridge=LATE_RIDGE,
):
    """Fit the pose and the prior's weights to ``target`` (a :class:`.TargetSurface` in object
    space) from the similarity ``sim`` (template -> object). ``seeds``: ``{vertex index: (3,)
    object-space point}`` held with a high weight. Returns :class:`PriorFit`.

    Template points: ``samples`` of the visible skin above the chin (as in the alignment). Pairs:
    the closest target vertex, onto its tangent plane; the 80 % closest with normals within 60
    degrees are kept. When the result fits worse than the start (that mean distance), the start
    is returned with all weights 0.
    """
    rng = np.random.default_rng(1)
    points = _align._subsample(target, 15000, rng)
    Vt = template.V
    above_chin = Vt[:, 1] > Vt[template.landmarks["gn"], 1]
    pool = np.flatnonzero((template.weights > 0.5) & ~template.boundary & above_chin)
    pick = np.sort(rng.choice(pool, size=min(samples, len(pool)), replace=False))
    seed_idx = np.array(sorted(seeds or {}), dtype=np.int64)
    seed_pos = np.array([seeds[i] for i in seed_idx], dtype=np.float64).reshape(-1, 3)
    rows = np.concatenate([pick, seed_idx])
    names, modes, late = prior.basis()
    X0, D = Vt[rows], modes[:, rows]  # (p, 3), (K, p, 3)
    normals0 = _vertex_normals(template)[rows]
    c = np.zeros(len(names))
    axes = np.repeat(np.eye(3)[None], len(seed_idx), axis=0).reshape(-1, 3)
    seed_w = 0.2 * len(pick) / max(len(seed_idx), 1)  # as the alignment weighs seeds
    start, its, start_score = sim, 0, None
    # stage 1: the pose and the modes not late; stage 2 (when there are late modes): those alone,
    # the pose and the others held
    stages = [np.r_[np.ones(7, bool), ~late]] + ([np.r_[np.zeros(7, bool), late]] if late.any() else [])
    for free in stages:
        for _ in range(iterations):
            its += 1
            X = X0 + np.einsum("k,kpj->pj", c, D)
            Q, n, keep, score = _pairs(points, sim, X[: len(pick)], normals0[: len(pick)])
            start_score = score if start_score is None else start_score
            # rows of the linearised problem (template frame): one per skin pair along its normal,
            # three per seed (point to point)
            rows_x = np.concatenate(
                [np.flatnonzero(keep), len(pick) + np.repeat(np.arange(len(seed_idx)), 3)]
            )
            U = sim.inverse_apply(np.vstack([Q[keep], np.repeat(seed_pos, 3, axis=0)]))
            N = np.vstack([n[keep] @ sim.R, axes])
            w = np.concatenate([np.ones(int(keep.sum())), np.full(3 * len(seed_idx), seed_w)])
            before = c
            lam = ridge if free[0] else late_ridge
            step, c = _gauss_newton_step(X[rows_x], D[:, rows_x], U, N, w, c, lam, free)
            sim = _compose(sim, step)
            if np.abs(step if free[0] else c - before).max() < 1e-5:
                break
    X = X0 + np.einsum("k,kpj->pj", c, D)
    score = _pairs(points, sim, X[: len(pick)], normals0[: len(pick)])[3]
    used = bool(score <= start_score)
    if not used:  # the prior made the fit worse (or failed): the bare template
        sim, c, score = start, np.zeros_like(c), start_score
    V = Vt + np.einsum("k,knj->nj", c, modes)
    coefficients = {name: float(v) for name, v in zip(names, c)}
    return PriorFit(similarity=sim, V=V, coefficients=coefficients, iterations=its, score=score, used=used)


def _pairs(points, sim, X, normals):
    """Pairs of the template points ``X`` (p, 3) (template frame, bare-template ``normals``)
    under ``sim``: ``(Q (p, 3) closest target vertices, n (p, 3) their normals, keep (p,), score)``;
    ``keep``: normals within 60 degrees and among the 80 % closest to the target's tangent plane;
    ``score``: their mean distance to it (template units)."""
    Y = sim.apply(X)
    _, j = points.tree.query(Y)
    Q, n = points.V[j], points.normals[j]
    dist = np.abs(np.einsum("ij,ij->i", Y - Q, n))
    # the modes are smooth (a few mm): the bare template's normals stand for the shaped one's
    agree = np.einsum("ij,ij->i", normals @ sim.R.T, n) > np.cos(np.radians(60.0))
    keep = agree & (dist <= np.quantile(dist[agree], 0.8)) if agree.any() else ~agree
    score = float(dist[keep].mean() / sim.scale) if keep.any() else np.inf
    return Q, n, keep, score


def _gauss_newton_step(X, D, U, N, w, c, ridge, free):
    """One linearised least-squares step of pose and weights together.

    Residual per row: ``N_i . ((1 + sigma) X_i + omega x X_i + tau + D_i dc - U_i)``; ``X`` (r, 3)
    the shaped template points, ``D`` (K, r, 3), ``U`` (r, 3) target points and ``N`` (r, 3) unit
    directions in the template frame, ``w`` (r,) weights. Minimises ``sum w r^2 + lam |c + dc|^2``
    (``lam``: ``ridge`` times the mean diagonal of the free weights' block) over the unknowns ``free``
    ((7 + K,) bool; the others do not move). Returns ``((7,) sigma, omega, tau; c + dc)``.
    """
    K = D.shape[0]
    J = np.hstack(
        [
            np.einsum("ij,ij->i", N, X)[:, None],
            np.cross(X, N),  # omega . (X x N) = N . (omega x X)
            N,
            np.einsum("kij,ij->ik", D, N),
        ]
    )
    r = np.einsum("ij,ij->i", N, U - X)
    H = J.T @ (w[:, None] * J)
    g = J.T @ (w * r)
    fitted = free[7:]
    lam = ridge * float(np.mean(np.diag(H)[7:][fitted])) if fitted.any() else 0.0
    H[7:, 7:] += lam * np.eye(K)
    g[7:] -= lam * c
    x = np.zeros(7 + K)
    x[free] = np.linalg.solve(H[np.ix_(free, free)], g[free])
    return x[:7], c + x[7:]


def _compose(sim, step):
    """``sim`` after the small similarity ``x -> exp(sigma) Rot(omega) x + tau`` of ``step``."""
    sigma, omega, tau = step[0], step[1:4], step[4:7]
    angle = float(np.linalg.norm(omega))
    Kx = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    if angle > 0:
        Kx = Kx / angle
        Rw = np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx
    else:
        Rw = np.eye(3)
    return _align.Similarity(
        scale=float(sim.scale * np.exp(sigma)), R=sim.R @ Rw, t=sim.t + sim.scale * sim.R @ tau
    )


def _vertex_normals(template):
    from .. import mesh as _mesh

    return _mesh.vertex_normals(template.V, template.face_verts, template.face_starts)
