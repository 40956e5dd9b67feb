"""Farkas anthropometric landmarks: names, left/right pairs, the hm08 defaults, anatomy checks.

Names follow Farkas, *Anthropometry of the Head and Face* (1994). Midline points have bare
names (``"prn"``); paired points carry the subject's side, ``"en_l"`` / ``"en_r"`` (subject's
left / right, not the viewer's).

A landmark set is a dict ``name -> vertex index`` into a mesh's vertex array ``V`` (n, 3).
Positions in mesh units; nothing here depends on the axis convention: the head's own frame
(lateral, up, forward) is computed from the landmarks (:func:`head_frame`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np

from .errors import HeadagingError
from .mesh import unit as _unit

#: Midline landmarks, top to bottom.
MIDLINE = ("tr", "g", "n", "prn", "sn", "ls", "sto", "li", "pg", "gn")
#: Paired landmarks (base names); each exists as ``<base>_l`` and ``<base>_r``.
PAIRED = ("en", "ex", "ps", "pi", "sci", "al", "ch", "zy", "go", "t", "sa", "sba", "pra", "pa")

DESCRIPTIONS = {
    "tr": "trichion: hairline on the midline",
    "g": "glabella: most prominent midline point between the brows",
    "n": "nasion: deepest midline point at the root of the nose",
    "prn": "pronasale: tip of the nose",
    "sn": "subnasale: where the columella meets the upper lip",
    "ls": "labiale superius: midpoint of the upper vermilion border",
    "sto": "stomion: midpoint of the lip seam",
    "li": "labiale inferius: midpoint of the lower vermilion border",
    "pg": "pogonion: most anterior point of the chin",
    "gn": "gnathion: lowest front point of the chin",
    "en": "endocanthion: inner eye corner",
    "ex": "exocanthion: outer eye corner",
    "ps": "palpebrale superius: highest point of the upper lid margin",
    "pi": "palpebrale inferius: lowest point of the lower lid margin",
    "sci": "superciliare: upper brow margin above the pupil",
    "al": "alare: most lateral point of the nasal wing",
    "ch": "cheilion: mouth corner",
    "zy": "zygion: most lateral point of the cheekbone",
    "go": "gonion: most lateral point of the jaw angle",
    "t": "tragion: notch above the tragus",
    "sa": "superaurale: highest point of the ear",
    "sba": "subaurale: lowest point of the ear lobe",
    "pra": "preaurale: front of the ear at the helix root",
    "pa": "postaurale: most posterior point of the ear",
}

#: Every landmark name, midline first then left/right pairs.
NAMES = MIDLINE + tuple(f"{b}_{s}" for b in PAIRED for s in ("l", "r"))

DATA_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")
HM08_LANDMARKS_PATH = os.path.join(DATA_DIR, "hm08_landmarks.json")


def base_name(name):
    """``"en_l"`` -> ``"en"``; midline names unchanged."""
    return name[:-2] if name.endswith(("_l", "_r")) else name


def side(name):
    """``"l"``, ``"r"`` or ``None`` (midline)."""
    return name[-1] if name.endswith(("_l", "_r")) else None


def mirror_name(name):
    """The name of the landmark on the other side (midline names map to themselves)."""
    s = side(name)
    if s is None:
        return name
    return f"{base_name(name)}_{'r' if s == 'l' else 'l'}"


def pairs():
    """``[(left, right), ...]`` for every paired landmark."""
    return [(f"{b}_l", f"{b}_r") for b in PAIRED]


def check_names(names):
    """Raise :class:`HeadagingError` for names that are not landmarks."""
    unknown = sorted(set(names) - set(NAMES))
    if unknown:
        raise HeadagingError(f"unknown landmark name(s) {', '.join(unknown)}; known: {', '.join(NAMES)}")


def load_hm08_defaults(path=HM08_LANDMARKS_PATH):
    """The committed hm08 landmark vertex indices, ``{name: index}`` (38 landmarks).

    They index ``hm08 head_skin.obj`` and every head derived from it (same vertex order).
    """
    with open(path, encoding="utf-8") as fh:
        doc = json.load(fh)
    out = {name: int(entry["vertex"]) for name, entry in doc["landmarks"].items()}
    check_names(out)
    return out


def hm08_vertex_count(path=HM08_LANDMARKS_PATH):
    """Vertex count of the hm08 head the default landmark file was made for (int)."""
    with open(path, encoding="utf-8") as fh:
        return int(json.load(fh)["vertex_count"])


def read_landmark_file(path):
    """Read a landmark JSON file: ``{"landmarks": {name: index or {"vertex": i}}}`` or a flat dict.

    Returns ``{name: int}``. Raises :class:`HeadagingError` on a malformed file.
    """
    from .jsonfile import read_json

    doc = read_json(path, "landmark")
    table = doc.get("landmarks", doc) if isinstance(doc, dict) else None
    if not isinstance(table, dict):
        raise HeadagingError(f"landmark file {path}: expected an object of name -> vertex index")
    out = {}
    for name, entry in table.items():
        value = entry.get("vertex") if isinstance(entry, dict) else entry
        if not isinstance(value, int) or isinstance(value, bool):
            raise HeadagingError(f"landmark file {path}: {name!r} needs an integer vertex index")
        out[name] = value
    check_names(out)
    return out


def check_indices(landmarks, n):
    """Raise unless every index is a vertex of an ``n``-vertex mesh."""
    bad = sorted(k for k, i in landmarks.items() if not 0 <= i < n)
    if bad:
        raise HeadagingError(
            f"landmark(s) {', '.join(bad)} refer to vertices outside 0..{n - 1}; "
            "were they placed on a different mesh?"
        )


def positions(V, landmarks):
    """``{name: (3,) position}`` of the landmark vertices."""
    V = np.asarray(V, dtype=np.float64)
    check_indices(landmarks, len(V))
    return {k: V[i] for k, i in landmarks.items()}


@dataclass(frozen=True)
class HeadFrame:
    """Orthonormal anatomical frame of a head, from its landmarks.

    ``lateral`` points to the subject's left, ``up`` from chin to brow, ``forward`` out of the
    face; ``origin`` is the mean of the landmarks projected on the mid-sagittal plane.
    """

    origin: np.ndarray
    lateral: np.ndarray
    up: np.ndarray
    forward: np.ndarray

    def matrix(self):
        """(3, 3) rows lateral, up, forward: ``R @ (p - origin)`` gives frame coordinates."""
        return np.stack([self.lateral, self.up, self.forward])

    def mirror(self):
        """(3, 3) reflection across the mid-sagittal plane (acts on displacement vectors)."""
        return np.eye(3) - 2.0 * np.outer(self.lateral, self.lateral)


def head_frame(P):
    """Anatomical frame from landmark positions ``P`` ({name: (3,)}).

    lateral: mean direction right -> left over the pairs present; up: gnathion (or the lowest
    midline point) to nasion (or the highest), made orthogonal; forward = lateral x up
    (for a person, left = up x forward). Needs at least one pair and two midline points.
    """
    diffs = [P[l] - P[r] for l, r in pairs() if l in P and r in P]
    mids = [m for m in MIDLINE if m in P]
    if not diffs or len(mids) < 2:
        raise HeadagingError("need at least one left/right pair and two midline landmarks to orient the head")
    lateral = _unit(np.mean([_unit(d) for d in diffs], axis=0))
    top = P["n"] if "n" in P else P[mids[0]]
    bottom = P["gn"] if "gn" in P else P[mids[-1]]
    up0 = top - bottom
    up = _unit(up0 - np.dot(up0, lateral) * lateral)
    forward = np.cross(lateral, up)
    pts = np.array(list(P.values()))
    centre = pts.mean(axis=0)
    mid_offsets = [np.dot(P[l] + P[r], lateral) / 2 for l, r in pairs() if l in P and r in P]
    origin = centre + (np.mean(mid_offsets) - np.dot(centre, lateral)) * lateral
    return HeadFrame(origin=origin, lateral=lateral, up=up, forward=forward)


def anatomy_problems(P, frame=None, planar=False):
    """Check landmark positions against anatomy. Returns a list of messages (empty = fine).

    Checks, where the landmarks are present: left landmarks lie on the subject's left (the
    face points the way the nose does: prn in front of the tragi), en medial to ex, ps above
    pi, sa above sba, prn the most anterior of the nose points (n, sn, al), sn above sto,
    n above prn above gn.

    ``planar``: the points are a frontal photograph's (x right, y down, z = 0): there is no
    depth, so the front/back checks are replaced by "the subject's left is the image's right".
    """
    frame = frame or head_frame(P)
    if planar:
        return _planar_problems(P, frame)
    R, o = frame.matrix(), frame.origin
    C = {k: R @ (p - o) for k, p in P.items()}  # columns: lateral, up, forward
    problems = []

    def have(*names):
        return all(n in C for n in names)

    if have("prn", "t_l", "t_r") and C["prn"][2] <= (C["t_l"][2] + C["t_r"][2]) / 2:
        problems.append(
            "landmarks on the wrong side: with these left/right labels the face points backwards "
            "(prn behind the tragi); left and right look swapped"
        )
    lateral_wrong = [l for l, r in pairs() if have(l, r) and C[l][0] <= C[r][0]]
    if lateral_wrong and len(lateral_wrong) < len([1 for l, r in pairs() if have(l, r)]):
        problems.append(
            f"left/right swapped for {', '.join(sorted(lateral_wrong))} (the left one lies right of its pair)"
        )
    for s in ("l", "r"):
        if have(f"en_{s}", f"ex_{s}") and abs(C[f"en_{s}"][0]) >= abs(C[f"ex_{s}"][0]):
            problems.append(f"en_{s} is not medial to ex_{s}")
        if have(f"ps_{s}", f"pi_{s}") and C[f"ps_{s}"][1] <= C[f"pi_{s}"][1]:
            problems.append(f"ps_{s} is not above pi_{s}")
        if have(f"sa_{s}", f"sba_{s}") and C[f"sa_{s}"][1] <= C[f"sba_{s}"][1]:
            problems.append(f"sa_{s} is not above sba_{s}")
    if "prn" in C:
        others = [k for k in ("n", "sn", "al_l", "al_r") if k in C]
        behind = [k for k in others if C[k][2] >= C["prn"][2]]
        if behind:
            problems.append(
                f"prn is not the most anterior nose point ({', '.join(behind)} lies in front of it)"
            )
    if have("sn", "sto") and C["sn"][1] <= C["sto"][1]:
        problems.append("sn is not above sto")
    if have("n", "prn", "gn") and not C["n"][1] > C["prn"][1] > C["gn"][1]:
        problems.append("n, prn, gn are not in top-to-bottom order")
    return problems


def _planar_problems(P, frame):
    problems = []
    if frame.lateral[0] <= 0:
        problems.append(
            "landmarks on the wrong side: the subject's left landmarks lie on the image's left "
            "(in a frontal photograph they lie on the image's right); left and right look swapped"
        )
    R, o = frame.matrix(), frame.origin
    C = {k: R @ (p - o) for k, p in P.items()}
    for s in ("l", "r"):
        if f"en_{s}" in C and f"ex_{s}" in C and abs(C[f"en_{s}"][0]) >= abs(C[f"ex_{s}"][0]):
            problems.append(f"en_{s} is not medial to ex_{s}")
    if all(k in C for k in ("n", "prn", "gn")) and not C["n"][1] > C["prn"][1] > C["gn"][1]:
        problems.append("n, prn, gn are not in top-to-bottom order")
    return problems


def validate(P, required=(), planar=False):
    """Raise :class:`HeadagingError` if required landmarks are missing or anatomy checks fail."""
    missing = [k for k in required if k not in P]
    if missing:
        raise HeadagingError(f"missing landmark(s) needed by the measurements: {', '.join(missing)}")
    problems = anatomy_problems(P, planar=planar)
    if problems:
        raise HeadagingError("landmarks fail anatomy checks: " + "; ".join(problems))


def mirror_vertex_map(V, tol=1e-6, frame=None):
    """For every vertex, the index of its mirror image across the head's mid-sagittal plane.

    ``frame`` defaults to the plane x = 0 (MakeHuman's symmetry). Vertices with no partner
    within ``tol`` get -1. Returns (n,) int64.
    """
    from scipy.spatial import cKDTree

    V = np.asarray(V, dtype=np.float64)
    if frame is None:
        mirrored = V * np.array([-1.0, 1.0, 1.0])
    else:
        d = (V - frame.origin) @ frame.lateral
        mirrored = V - 2.0 * d[:, None] * frame.lateral
    dist, idx = cKDTree(V).query(mirrored)
    return np.where(dist <= tol, idx, -1).astype(np.int64)


def nearest_vertices(V, points):
    """Index of the vertex nearest each point (k, 3) -> (k,) int64."""
    from scipy.spatial import cKDTree

    return (
        cKDTree(np.asarray(V, dtype=np.float64))
        .query(np.asarray(points, dtype=np.float64))[1]
        .astype(np.int64)
    )


def resolve(V, stored, vertex_count=None):
    """Landmark vertex indices on mesh ``V`` from stored ``{name: (index_hint, position)}``.

    ``vertex_count`` is the mesh's vertex count when the landmarks were stored. While it
    matches, the index hints are used (the topology is unchanged, whatever the shape). After
    a refinement or a topology edit it differs, and each landmark moves to the vertex nearest
    its stored position. Returns ``{name: index}``.
    """
    V = np.asarray(V, dtype=np.float64)
    if not stored:
        return {}
    names = list(stored)
    hint = np.array([stored[k][0] for k in names], dtype=np.int64)
    valid = (hint >= 0) & (hint < len(V))
    if vertex_count is not None and vertex_count == len(V) and valid.all():
        return {k: int(i) for k, i in zip(names, hint)}
    pos = np.array([stored[k][1] for k in names], dtype=np.float64)
    return {k: int(i) for k, i in zip(names, nearest_vertices(V, pos))}
