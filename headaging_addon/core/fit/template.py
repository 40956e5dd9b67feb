"""The hm08 template the landmark fit deforms onto a head: positions, faces, data weights.

``hm08_template.npz`` (beside this module, CC0, made by ``tools/make_fit_test_heads.py
template``) holds the MakeHuman hm08 ``head_skin.obj``: ``V`` (4280, 3) float32 decimetres,
+Y up, +Z forward, subject's left = +X; ``quads`` (4256, 4) int16; ``visibility`` (4280,)
float32, the fraction of rays around each vertex normal that leave the head (about 0 deep in
the closed eye sockets and the mouth pocket). The landmark vertices are those of
``data/hm08_landmarks.json``.

The template is kept centred (``V`` minus its bounding-box centre, ``offset``) so the affine
unknowns of the registration are well conditioned.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np

from .. import landmarks as lm
from .. import mesh as _mesh

TEMPLATE_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "hm08_template.npz")
#: millimetres per template unit (hm08 is in decimetres)
MM_PER_UNIT = 100.0
#: template axes in its own coordinates: lateral (subject's left), up, forward
LATERAL, UP, FORWARD = np.eye(3)


@dataclass(frozen=True, eq=False)
class Template:
    V: np.ndarray  # (n, 3) float64, centred decimetres
    offset: np.ndarray  # (3,) the centre taken off (hm08 object space = V + offset)
    face_verts: np.ndarray  # (k,) int64
    face_starts: np.ndarray  # (m + 1,) int64
    edges: np.ndarray  # (e, 2) int64 unique undirected edges
    weights: np.ndarray  # (n,) float64 data-term weight in [0, 1]
    boundary: np.ndarray  # (n,) bool, on the neck cut
    landmarks: dict  # name -> vertex index
    face_region: np.ndarray  # (n,) bool, the face (between the ears, below the brow ridge band)
    visibility: np.ndarray  # (n,) float64 ray visibility, averaged with the mirror vertex's

    @property
    def n(self):
        return len(self.V)

    def landmark_indices(self, names=None):
        names = list(self.landmarks) if names is None else list(names)
        return names, np.array([self.landmarks[k] for k in names], dtype=np.int64)


def _symmetric(visibility, mirror):
    """Visibility (n,) averaged with the mirror vertex's (hm08 is symmetric; the ray sample is not)."""
    vis = np.asarray(visibility, dtype=np.float64)
    ok = mirror >= 0
    return np.where(ok, 0.5 * (vis + vis[np.where(ok, mirror, 0)]), vis)


def data_weights(visibility, edges, rings=3):
    """Data weight (n,): 1 on the visible skin (``visibility`` (n,) >= 0.3, as
    :attr:`Template.visibility`) and up to ``rings`` edges ``edges`` (e, 2) into the pockets (the
    lid and lip margins), 0 deeper."""
    vis = np.asarray(visibility, dtype=np.float64)
    seen = vis >= 0.3
    n = len(vis)
    for _ in range(rings):
        grow = np.zeros(n, dtype=bool)
        grow[edges[:, 0][seen[edges[:, 1]]]] = True
        grow[edges[:, 1][seen[edges[:, 0]]]] = True
        seen |= grow
    return seen.astype(np.float64)


@functools.lru_cache(maxsize=1)
def load_template(path=TEMPLATE_PATH):
    """The hm08 :class:`Template` (read once per process)."""
    with np.load(path) as data:
        V = data["V"].astype(np.float64)
        quads = data["quads"].astype(np.int64)
        vis = data["visibility"].astype(np.float64)
    offset = (V.min(axis=0) + V.max(axis=0)) / 2.0
    V = V - offset
    fv, fs = _mesh.faces_from_array(quads)
    E, _, counts = _mesh.unique_edges(fv, fs)
    boundary = np.zeros(len(V), dtype=bool)
    boundary[E[counts == 1].ravel()] = True
    marks = lm.load_hm08_defaults()
    P = {k: V[i] for k, i in marks.items()}
    # the face: in front of the tragi, between the brow (sci) and below the chin (gn)
    front = V[:, 2] > 0.5 * (P["t_l"][2] + P["prn"][2])
    band = (V[:, 1] < P["sci_l"][1] + 0.25) & (V[:, 1] > P["gn"][1] - 0.1)
    vis = _symmetric(vis, lm.mirror_vertex_map(V + offset, tol=1e-4))
    weights = data_weights(vis, E)
    for arr in (V, fv, fs, E, boundary, vis):
        arr.flags.writeable = False
    return Template(
        V=V,
        offset=offset,
        face_verts=fv,
        face_starts=fs,
        edges=E,
        weights=weights,
        boundary=boundary,
        landmarks=marks,
        face_region=front & band,
        visibility=vis,
    )
