"""The whole fit: check the head, align, shape, register, carry the landmarks over, say how sure it is.

:func:`fit_landmarks` takes a head mesh of any topology, orientation and unit and returns a
:class:`FitResult`: for each of the 38 hm08 landmarks its position on the head's surface
(object space and units), the nearest vertex, the residual (distance from the deformed
template's landmark to that surface point, object units) and an uncertainty.

Checks, each a :class:`FitError` (a :class:`HeadagingError` carrying a report) naming the
problem: no faces (a point cloud), too few vertices, a shape the template does not fit
rigidly (not a head: a cube, a torus), too little of the face found on the surface (a large
part missing), and landmarks whose fit is uncertain (named, never placed silently).

A landmark is *uncertain* when its residual exceeds :data:`MAX_RESIDUAL_MM` (not checked for the
landmarks the template has inside a pocket, the mouth corners, whose pocket a scan does not
have: their placement follows the skin around them), when fewer than
half the template vertices around it (within :data:`NEIGHBOURHOOD_MM`) found a surface point,
or when its neighbourhood still moved more than :data:`MAX_LAST_STEP_MM` on average in the last
iteration (the fit did not converge there). Its ``uncertainty`` (mm) is the root of the sum of squares of the residual and
the RMS distance of its neighbourhood to the surface, plus a tenth of its motion over the last
stiffness stage (a landmark still travelling at the lowest stiffness is less certain).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import HeadagingError
from . import align as _align
from . import masks as _masks
from . import nicp as _nicp
from . import prior as _prior
from . import template as _template
from .target import prepare_target
from .template import MM_PER_UNIT, load_template

#: trimmed rigid distance (mm of a real head) above which the mesh is not taken for a head
MAX_RIGID_MM = 6.0
#: least fraction of the template's face vertices that must find the surface
MIN_FACE_COVERAGE = 0.7
#: below this the mesh is taken for something else than a head
NOT_A_HEAD_COVERAGE = 0.3
MAX_RESIDUAL_MM = 3.0
NEIGHBOURHOOD_MM = 10.0
MAX_LAST_STEP_MM = 0.5
#: the NICP's pull along the surface with the prior, on smooth skin (0: the prior's shape decides
#: where a vertex sits along it; the data term only closes the gap across it); 1 without the prior
PRIOR_KAPPA = 0.0
#: hm08 masks where, with the prior, the NICP pulls along the surface too (kappa = the mask's
#: value): the ears and the lips, whose folds and rims say where a vertex belongs along the skin
FEATURE_MASKS = ("ears", "lips")
#: most angle (degrees) between paired normals in the feature masks (60 elsewhere)
FEATURE_MAX_ANGLE = 45.0
#: stiffness the lips keep at every stage (its square added to the stage's, in proportion to the
#: lips mask): the mouth corners sit in the mouth pocket, which has no data, and follow the lip
#: margins, which the schedule's last, low stiffness would let slide along the skin
LIPS_STIFFNESS = 0.35
#: the NICP's stiffness schedule with the prior (from its shape, lower at the end than
#: :data:`.nicp.SCHEDULE`, which the fit without the prior keeps: there it would not converge)
PRIOR_SCHEDULE = _nicp.SCHEDULE[:-1] + ((0.8, 0.10), (0.2, 0.08))
#: most iterations of a stage with the prior, and the least of each stage: the last three (the
#: lowest stiffnesses, where the ears' rims still move when the rest has settled) run them all
#: (see :func:`.nicp.register`); the first three stop once settled
PRIOR_ITERATIONS = 6
PRIOR_MIN_ITERATIONS = (1, 1, 1, 6, 6, 6)
#: edge rings of data weight into the mouth pocket around the lips (3 elsewhere, see
#: :mod:`.template`): deeper lip-margin vertices pair with the walls of a head's own mouth pocket
#: where it has one, and pull the mouth corners back into it, the more so the finer it is sampled
MOUTH_RINGS = 1
#: template vertices within this distance (mm) of sto, ch_l or ch_r take :data:`MOUTH_RINGS`
MOUTH_RADIUS_MM = 25.0
COMMON_UNITS = {1.0: "m", 0.1: "dm", 0.01: "cm", 0.001: "mm", 0.0254: "in"}


class FitError(HeadagingError):
    """The fit failed or is unsure; ``report`` holds what was measured (for ``--report``)."""

    def __init__(self, message, report):
        super().__init__(message)
        self.report = report


@dataclass
class FitResult:
    landmarks: dict  # name -> {"position": [x, y, z], "vertex": i, "residual": r}
    uncertainty_mm: dict  # name -> float
    uncertain: list  # names
    metres_per_unit: float  # estimated from the head's size
    similarity: object  # align.Similarity, template (centred dm) -> object space
    deformed: np.ndarray  # (4280, 3) the fitted template in object space
    report: dict = field(default_factory=dict)

    def vertices(self):
        """``{name: vertex index}`` (what the shape and age tools take)."""
        return {k: v["vertex"] for k, v in self.landmarks.items()}

    def positions(self):
        return {k: np.array(v["position"]) for k, v in self.landmarks.items()}


def units(metres_per_unit):
    """``{"metres_per_unit": m, "name": unit or None, "estimated": raw}``: snapped to a common
    unit when within 30 % of one."""
    for m, name in COMMON_UNITS.items():
        if abs(math.log(metres_per_unit / m)) < math.log(1.3):
            return {"metres_per_unit": m, "name": name, "estimated": round(metres_per_unit, 6)}
    return {
        "metres_per_unit": round(metres_per_unit, 6),
        "name": None,
        "estimated": round(metres_per_unit, 6),
    }


def _prior_options():
    """The NICP's options with the prior, each per template vertex (4280,): ``kappa``, the pull
    along the surface, :data:`PRIOR_KAPPA` on smooth skin and up to 1 in the
    :data:`FEATURE_MASKS`; ``cos_normal``, the least cosine between paired normals, stricter
    (up to :data:`FEATURE_MAX_ANGLE`, in proportion to the mask) inside them, so a pull does not
    cross to the other side of a thin fold (an ear lobe, a lip); ``extra_stiffness``, the squared
    stiffness the lips keep (:data:`LIPS_STIFFNESS`)."""
    names, values = _masks.load_masks()
    feature = values[:, [names.index(k) for k in FEATURE_MASKS]].max(axis=1, initial=0.0)
    cos_normal = _nicp.COS_NORMAL + feature * (np.cos(np.radians(FEATURE_MAX_ANGLE)) - _nicp.COS_NORMAL)
    lips = values[:, names.index("lips")]
    return {
        "kappa": np.maximum(PRIOR_KAPPA, feature),
        "cos_normal": cos_normal,
        "extra_stiffness": LIPS_STIFFNESS**2 * lips,
    }


@functools.lru_cache(maxsize=1)
def mouth_weights():
    """The template's data weights (4280,) with only :data:`MOUTH_RINGS` edge rings of the mouth
    pocket kept within :data:`MOUTH_RADIUS_MM` of the mouth (sto, ch_l, ch_r); elsewhere as
    :func:`.template.load_template` has them (3 rings)."""
    template = load_template()
    shallow = _template.data_weights(template.visibility, template.edges, rings=MOUTH_RINGS)
    near = np.zeros(template.n, dtype=bool)
    for name in ("sto", "ch_l", "ch_r"):
        near |= np.linalg.norm(template.V - template.V[template.landmarks[name]], axis=1) < (
            MOUTH_RADIUS_MM / MM_PER_UNIT
        )
    weights = np.where(near, np.minimum(template.weights, shallow), template.weights)
    weights.flags.writeable = False
    return weights


def _seed_vertices(template, seeds_tf):
    return {template.landmarks[k]: p for k, p in seeds_tf.items()}


def fit_landmarks(
    V, face_verts, face_starts, seeds=None, what="the mesh", schedule=None, reuse=True, prior=True
):
    """Find the 38 hm08 landmarks on a head mesh (any topology, pose, unit).

    ``V`` (n, 3) object-space positions; faces as in :mod:`headaging_addon.core.mesh`;
    ``seeds``: ``{landmark name: (3,) object-space point}`` for a hard start. ``prior``: True for
    the shipped shape prior (:mod:`.prior`), a :class:`.prior.ShapePrior`, or False for none (the
    NICP then starts from the bare template and pulls along the skin, ``kappa`` 1). Returns a
    :class:`FitResult`; raises :class:`FitError` / :class:`HeadagingError` (see module notes).
    """
    template = load_template()
    target = prepare_target(V, face_verts, face_starts, what)
    report = {"vertices": int(len(V)), "seeds": sorted(seeds or {})}
    seeds = {k: np.asarray(p, dtype=np.float64) for k, p in (seeds or {}).items()}
    alignment = _align.align(template, target, seeds=seeds)
    sim = alignment.similarity
    rigid_mm = alignment.score * MM_PER_UNIT
    report["rigid"] = {
        "trimmed_distance_mm": round(rigid_mm, 3),
        "scale": sim.scale,
        "candidates": alignment.candidates,
        "iterations": alignment.iterations,
    }
    if rigid_mm > MAX_RIGID_MM:
        raise FitError(
            f"{what} does not look like a head: the hm08 template fits it no closer than "
            f"{rigid_mm:.1f} mm on average after the best rigid and scale alignment (a head fits "
            f"within {MAX_RIGID_MM:g} mm); if it is a head, give --seed points (prn, en_l, en_r, ch_l, ch_r)",
            report,
        )
    if prior is True:
        prior = _prior.load_prior()
    if prior:
        shaped = _prior.fit_prior(template, target, sim, prior, seeds=_seed_vertices(template, seeds))
        report["prior"] = {
            "coefficients": shaped.coefficients,
            "iterations": shaped.iterations,
            "used": shaped.used,
        }
        if not shaped.used:
            prior = False
        else:
            sim = shaped.similarity
            template = dataclasses.replace(template, V=shaped.V, weights=mouth_weights())
    local = target.transformed(1.0 / sim.scale, sim.R.T, -sim.R.T @ sim.t / sim.scale)
    seeds_tf = {k: sim.inverse_apply(p) for k, p in seeds.items()}
    res = _nicp.register(
        template,
        local,
        seeds=_seed_vertices(template, seeds_tf),
        schedule=schedule or (PRIOR_SCHEDULE if prior else _nicp.SCHEDULE),
        reuse=reuse,
        **(_prior_options() if prior else {"kappa": 1.0}),
        **({"max_iterations": PRIOR_ITERATIONS, "min_iterations": PRIOR_MIN_ITERATIONS} if prior else {}),
    )
    report["nonrigid"] = {"stages": res.stages, "converged": bool(res.converged)}
    # the template's own data weights: the mouth's (:func:`mouth_weights`) count a pair found too
    face = template.face_region & (load_template().weights > 0)
    coverage = float(res.paired[face].mean())
    report["face_coverage"] = round(coverage, 4)
    if coverage < NOT_A_HEAD_COVERAGE:
        raise FitError(
            f"{what} does not look like a head: only {coverage:.0%} of the template's face found a "
            "surface to fit after the alignment (a head with its face gives 90 % or more)",
            report,
        )
    if coverage < MIN_FACE_COVERAGE:
        raise FitError(
            f"a large part of the head is missing in {what}: only {coverage:.0%} of the template's "
            f"face found a surface to fit (at least {MIN_FACE_COVERAGE:.0%} needed)",
            report,
        )
    return _transfer(template, target, sim, res, report, what)


def _transfer(template, target, sim, res, report, what):
    """Carry the landmarks from the fitted template to the surface; measure their certainty."""
    names, idx = template.landmark_indices()
    carried = sim.apply(res.V[idx])
    Q, dist, vert = target.closest_points(carried)
    mm_per_object_unit = MM_PER_UNIT / sim.scale  # template unit = s object units
    metres_per_unit = mm_per_object_unit / 1000.0
    radius = NEIGHBOURHOOD_MM / MM_PER_UNIT
    out, unc, uncertain, reasons = {}, {}, [], {}
    for k, name in enumerate(names):
        near = np.flatnonzero(
            (np.linalg.norm(template.V - template.V[idx[k]], axis=1) < radius) & (template.weights > 0)
        )
        matched = res.matched[near].mean() if len(near) else 0.0
        local_rms = float(np.sqrt(np.mean(res.distance[near][res.matched[near]] ** 2))) if matched else 1.0
        residual_mm = float(dist[k] * mm_per_object_unit)
        motion_mm = float(res.last_motion[idx[k]] * MM_PER_UNIT)
        step_mm = float(np.mean(res.last_step[near]) * MM_PER_UNIT) if len(near) else 0.0
        in_skin = template.weights[idx[k]] > 0  # a landmark in a pocket (ch) has no surface of its own
        unc[name] = round(math.hypot(residual_mm, local_rms * MM_PER_UNIT) + 0.1 * motion_mm, 3)
        why = [
            w
            for w, bad in (
                (f"residual {residual_mm:.1f} mm", residual_mm > MAX_RESIDUAL_MM and in_skin),
                (f"{matched:.0%} of its neighbourhood on the surface", matched < 0.5),
                (f"still moving {step_mm:.2f} mm per step", step_mm > MAX_LAST_STEP_MM),
            )
            if bad
        ]
        if why:
            uncertain.append(name)
            reasons[name] = "; ".join(why)
        out[name] = {
            "position": [float(x) for x in Q[k]],
            "vertex": int(vert[k]),
            "residual": float(dist[k]),
        }
    report["uncertainty_mm"] = unc
    report["uncertain"] = uncertain
    report["uncertain_why"] = reasons
    result = FitResult(
        landmarks=out,
        uncertainty_mm=unc,
        uncertain=uncertain,
        metres_per_unit=metres_per_unit,
        similarity=sim,
        deformed=sim.apply(res.V),
        report=report,
    )
    if uncertain:
        raise FitError(
            f"the fit on {what} is uncertain for {len(uncertain)} landmark(s): "
            + ", ".join(f"{k} ({reasons[k]})" for k in uncertain)
            + "; nothing was placed. Give --seed points for them (NAME=X,Y,Z) or place them by hand",
            dict(report, landmarks=out),
        )
    return result
