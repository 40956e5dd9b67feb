"""Soft-tissue aging: the regions that descend, bulge or hollow with age, as one smooth field.

Measurements between landmarks (:mod:`.anthropometry`) say how the face's proportions change;
they say nothing of what happens between the landmarks, where an old face shows most: jowls
along the mandible border, the malar fat pad sliding down, a fuller cheek beside the
nasolabial fold, lower-lid bags above a tear trough, the brow tail dropping, temples and
cheeks hollowing, the neck sagging. Each region here is a displacement of fixed direction in
the head's anatomical frame (from its landmarks), weighted by a compactly supported Wendland
C2 kernel around a centre placed from the landmarks; its size grows linearly with age after
an onset age, at the rate of ``data/soft_tissue_aging.csv`` (by sex, with the reasoning and
sources; every row is an estimate, the literature gives directions but few millimetres).

:func:`.anthropometry.age_head` adds this field to the shape change for the same ages (the
landmark warp then carries only the landmark motion the field leaves, so the measurement
targets are still met, and the fold check covers the sum).

The kernel's slope is bounded (at most 2.1 x size / radius), so sizes well below the radius
cannot fold the surface. Nasal tip droop and earlobe elongation are not regions here: the
measurement rows already move prn and sba (n-prn, sa-sba and the lobe lengths).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .. import landmarks as lm
from ..csvfile import read_rows
from ..demographics import sex_code
from ..errors import HeadagingError
from ..mesh import unit as _unit

TABLE_PATH = os.path.join(lm.DATA_DIR, "soft_tissue_aging.csv")
REGIONS = (
    "jowl",
    "malar",
    "nasolabial",
    "lower_lid_bag",
    "tear_trough",
    "lateral_brow",
    "temple",
    "cheek_hollow",
    "neck",
)


@dataclass(frozen=True)
class RegionRate:
    """One row of the table: a region's growth for one sex (mm per decade after ``onset_age``)."""

    region: str
    sex: str
    onset_age: float
    change_per_decade_mm: float
    radius_mm: float
    status: str

    def __post_init__(self):
        """Refuse a rate the field cannot use: an unknown region, or a size that could fold the surface."""
        if self.region not in REGIONS:
            raise HeadagingError(f"unknown region {self.region!r}; known: {', '.join(REGIONS)}")
        if not (self.radius_mm > 0 and np.isfinite(self.change_per_decade_mm)):
            raise HeadagingError("radius must be > 0 and the rate finite")
        if 2.1 * abs(self.change_per_decade_mm) * 7 >= self.radius_mm:
            raise HeadagingError("70 years at this rate could fold the surface (radius too small)")


def load_rates(path=TABLE_PATH):
    """{(region, sex "F"/"M"): RegionRate} from the soft-tissue table; checks every row."""
    rows = read_rows(path, RegionRate, "soft-tissue table", convert={"sex": sex_code})
    rates = {(rate.region, rate.sex): rate for _, rate in rows}
    missing = [(r, s) for r in REGIONS for s in "FM" if (r, s) not in rates]
    if missing:
        raise HeadagingError(f"{os.path.basename(path)}: no row for {missing[0][0]} ({missing[0][1]})")
    return rates


def wendland(q):
    """Wendland C2 kernel ``(1 - q)^4 (4 q + 1)`` for ``q < 1``, 0 beyond; 1 at ``q = 0``."""
    q = np.clip(np.asarray(q, dtype=np.float64), 0.0, 1.0)
    return (1.0 - q) ** 4 * (4.0 * q + 1.0)


def region_anchors(P, frame, mm):
    """Centres and directions of every region: ``{region: [(centre (3,), direction (3,)), ...]}``.

    P: {landmark name: (3,) position}; frame: :class:`~headaging_addon.core.landmarks.HeadFrame`;
    mm: model units per millimetre. Paired regions give one entry per side present.
    """
    U, F = frame.up, frame.forward
    out = {r: [] for r in REGIONS}
    for s, sign in (("l", 1.0), ("r", -1.0)):
        L = sign * frame.lateral  # away from the midline on this side

        def has(*names, s=s):
            return all(f"{n}_{s}" in P for n in names)

        def p(name, s=s):
            return P[f"{name}_{s}"]

        if has("go") and "gn" in P:
            out["jowl"].append((0.5 * (p("go") + P["gn"]), _unit(-U + 0.25 * L)))
        if has("zy", "al"):
            out["malar"].append((p("al") + 0.45 * (p("zy") - p("al")) - 4 * mm * U, _unit(-U - 0.2 * F)))
            if has("ch"):
                out["nasolabial"].append((0.5 * (p("al") + p("ch")) + 9 * mm * L, _unit(F + 0.2 * L)))
        if has("en", "ex"):
            out["lower_lid_bag"].append((0.5 * (p("en") + p("ex")) - 7 * mm * U, F))
            out["tear_trough"].append((p("en") - 11 * mm * U + 3 * mm * L, -F))
            out["lateral_brow"].append((p("ex") + 13 * mm * U + 2 * mm * L, -U))
        if has("ex", "t"):
            out["temple"].append((p("ex") + 0.45 * (p("t") - p("ex")) + 14 * mm * U, -L))
        if has("zy", "go"):
            out["cheek_hollow"].append((0.5 * (p("zy") + p("go")) + 10 * mm * F, -L))
    if "gn" in P:
        out["neck"].append((P["gn"] - 30 * mm * U - 12 * mm * F, _unit(-0.8 * U + 0.6 * F)))
    return out


def region_size_mm(rate, from_age, to_age):
    """Signed size (mm) of a region's change from ``from_age`` to ``to_age`` (negative: younger)."""
    start, end = max(float(from_age), rate.onset_age), max(float(to_age), rate.onset_age)
    return rate.change_per_decade_mm * (end - start) / 10.0


def soft_tissue_displacement(V, P, frame, mm_per_unit, sex, from_age, to_age, *, rates=None, regions=REGIONS):
    """Displacement (n, 3) in model units of every vertex of ``V`` (n, 3) by soft-tissue aging.

    P: {landmark: (3,)} positions on ``V``; frame: the head's anatomical frame; mm_per_unit:
    millimetres per model unit; sex: "female"/"male"; ages in years. Centres snap to the nearest
    vertex of ``V`` (the landmark recipes can fall a little inside the head). Returns
    ``(S, report)`` where report lists per region its size in mm and the vertices it moves.
    """
    V = np.asarray(V, dtype=np.float64)
    if not (np.isfinite(mm_per_unit) and mm_per_unit > 0):
        raise HeadagingError(f"mm_per_unit must be a positive number, got {mm_per_unit!r}")
    sx = sex_code(sex)
    rates = rates or load_rates()
    mm = 1.0 / mm_per_unit
    anchors = region_anchors(P, frame, mm)
    tree = cKDTree(V)
    S = np.zeros_like(V)
    report = {}
    for region in regions:
        rate = rates[(region, sx)]
        size = region_size_mm(rate, from_age, to_age)
        radius = rate.radius_mm * mm
        moved = 0
        for centre, direction in anchors[region]:
            centre = V[tree.query(centre)[1]]
            idx = np.asarray(tree.query_ball_point(centre, radius), dtype=np.int64)
            if size == 0.0 or not len(idx):
                continue
            w = wendland(np.linalg.norm(V[idx] - centre, axis=1) / radius)
            S[idx] += (size * mm) * w[:, None] * direction
            moved += int(np.count_nonzero(w))
        report[region] = {
            "size_mm": round(size, 4),
            "sides": len(anchors[region]),
            "vertices": moved,
            "status": rate.status,
        }
    return S, report
