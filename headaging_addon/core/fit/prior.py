"""A linear shape prior of the hm08 head, fitted together with the pose before the non-rigid ICP.

The template's shape is ``V + sum_k c_k D_k``: ``D_k`` (4280, 3) are deformation modes of the
hm08 head in the template's frame (decimetres), ``c`` their weights. :func:`fit_prior` alternates
a trimmed similarity step (Umeyama, as in :mod:`.align`) with a ridge-regularised linear
least-squares step for ``c`` on the same pairs, point to plane (the distance along the target's
normal only, so the shape, not the pairing, decides where a template vertex slides to along the
skin). The non-rigid ICP then starts from that shape, and its stiffness holds the deformation
near it instead of near the bare template.

``hm08_prior.npz`` (beside this module, CC0, made by ``tools/make_fit_test_heads.py prior``):
``modes`` (K, 4280, 3) float32 decimetres and their ``names``. The shipped modes are MPFB2's
six ethnic macro shape keys at young age (ethnicity x gender), each with its own rigid and scale
part relative to Basis taken off.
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
#: alternations of the pose and the shape weights
ITERATIONS = 12


@dataclass(frozen=True, eq=False)
class ShapePrior:
    names: tuple  # (K,) mode names
    modes: np.ndarray  # (K, n, 3) float64, template units (dm)

    def without(self, *names):
        """The prior without the modes named (unknown names are an error)."""
        unknown = sorted(set(names) - set(self.names))
        if unknown:
            raise KeyError(f"no prior mode(s) {', '.join(unknown)}")
        keep = [k for k, n in enumerate(self.names) if n not in names]
        return ShapePrior(names=tuple(self.names[k] for k in keep), modes=self.modes[keep])


@functools.lru_cache(maxsize=1)
def load_prior(path=PRIOR_PATH):
    """The shipped :class:`ShapePrior` (read once per process)."""
    with np.load(path) as data:
        modes = data["modes"].astype(np.float64)
        names = tuple(str(n) for n in data["names"])
    modes.flags.writeable = False
    return ShapePrior(names=names, modes=modes)


@dataclass(frozen=True)
class PriorFit:
    similarity: _align.Similarity  # template frame -> object space
    V: np.ndarray  # (n, 3) the template shaped by the prior (template frame)
    coefficients: dict  # mode name -> weight
    iterations: int
    score: float  # trimmed mean distance of the last pairs (template units)


def fit_prior(template, target, sim, prior, seeds=None, samples=3000, iterations=ITERATIONS, ridge=RIDGE):
    """Fit the pose and the prior's weights to ``target`` (a :class:`.TargetSurface` in object
    space) from the similarity ``sim`` (template -> object). ``seeds``: ``{vertex index: (3,)
    object-space point}`` held with a high weight. Returns :class:`PriorFit`.

    Template points: ``samples`` of the visible skin above the chin (as in the alignment). Pairs:
    the closest target vertex, onto its tangent plane; the 80 % closest with normals within 60
    degrees are kept.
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
    X0, D = Vt[rows], prior.modes[:, rows]  # (p, 3), (K, p, 3)
    normals0 = _vertex_normals(template)[rows]
    c = np.zeros(len(prior.names))
    score, its = np.inf, 0
    cos_max = np.cos(np.radians(60.0))
    for its in range(1, iterations + 1):
        X = X0 + np.einsum("k,kpj->pj", c, D)
        Y = sim.apply(X[: len(pick)])
        _, j = points.tree.query(Y)
        Q, n = points.V[j], points.normals[j]
        Q = Y - np.einsum("ij,ij->i", Y - Q, n)[:, None] * n  # onto the tangent plane
        dist = np.linalg.norm(Y - Q, axis=1)
        # the modes are smooth (a few mm): the bare template's normals stand for the shaped one's
        agree = np.einsum("ij,ij->i", normals0[: len(pick)] @ sim.R.T, n) > cos_max
        keep = agree & (dist <= np.quantile(dist[agree], 0.8)) if agree.any() else ~agree
        score = float(dist[keep].mean() / sim.scale)
        used = np.concatenate([np.flatnonzero(keep), len(pick) + np.arange(len(seed_idx))])
        w = np.ones(len(used))
        w[keep.sum() :] = 0.2 * keep.sum() / max(len(seed_idx), 1)  # as the alignment weighs seeds
        Qs = np.vstack([Q[keep], seed_pos])
        sim = _align.umeyama(X[used], Qs, w)
        # pose step above, shape step here (template frame): point to plane on the skin, point to
        # point at the seeds (a zero normal marks them)
        normals = np.vstack([n[keep] @ sim.R, np.zeros((len(seed_idx), 3))])
        c = _solve_weights(X0[used], D[:, used], sim.inverse_apply(Qs), normals, w, ridge)
    V = Vt + np.einsum("k,knj->nj", c, prior.modes)
    coefficients = {name: float(v) for name, v in zip(prior.names, c)}
    return PriorFit(similarity=sim, V=V, coefficients=coefficients, iterations=its, score=score)


def _solve_weights(X0, D, U, nt, w, ridge):
    """``c`` minimising ``sum_i w_i r_i^2 + lam |c|^2``: ``r_i = nt_i . (X0_i + D_i c - U_i)`` where
    ``nt_i`` is a unit normal, and the full 3-vector difference where ``nt_i`` is zero (seeds)."""
    plane = np.linalg.norm(nt, axis=1) > 0
    A_plane = np.einsum("kpj,pj->pk", D[:, plane], nt[plane])
    b_plane = np.einsum("pj,pj->p", U[plane] - X0[plane], nt[plane])
    A_point = D[:, ~plane].transpose(1, 2, 0).reshape(-1, D.shape[0])
    b_point = (U[~plane] - X0[~plane]).ravel()
    A = np.vstack([A_plane, A_point])
    b = np.concatenate([b_plane, b_point])
    ww = np.concatenate([w[plane], np.repeat(w[~plane], 3)])
    N = A.T @ (ww[:, None] * A)
    lam = ridge * float(np.mean(np.diag(N))) if len(N) else 0.0
    return np.linalg.solve(N + lam * np.eye(len(N)), A.T @ (ww * b)) if len(N) else np.zeros(0)


def _vertex_normals(template):
    from .. import mesh as _mesh

    return _mesh.vertex_normals(template.V, template.face_verts, template.face_starts)
