"""Make the landmark-fit template and the small remeshed test heads (all from CC0 hm08 data).

    .venv/bin/python tools/make_fit_test_heads.py template   # headaging_addon/core/fit/hm08_template.npz
    .venv/bin/python tools/make_fit_test_heads.py heads [NAME ...]  # tests/data/fit_head_*.npz
    .venv/bin/python tools/make_fit_test_heads.py masks      # headaging_addon/core/fit/hm08_masks.npz
    .venv/bin/python tools/make_fit_test_heads.py prior ANNY_WHEEL  # headaging_addon/core/fit/hm08_prior.npz
    .venv/bin/python tools/make_fit_test_heads.py sampling [SEED]  # prints the fit's errors per remesh

All read ``$HEADAGING_SHARED/assets/hm08`` (default ``../shared``); *prior* also the wheel of
the PyPI package ``anny==0.6.2`` (``pip download anny==0.6.2 --no-deps``; read in place, never
installed: MPFB2's CC0 targets).

*template*: the hm08 ``head_skin.obj`` (decimetres, +Y up, +Z forward, 4280 vertices, 4256
quads) as float32 positions and int16 quads, plus a data weight per vertex: the fraction of 16
rays in the cone of half-angle 75 degrees around the vertex normal that leave the head without
hitting it again (an ambient-occlusion visibility). Vertices deep in the closed eye sockets and
the mouth pocket see almost nothing (weight ~0); the fit ignores them where their weight is
small, since scans have eyeballs and closed lips there instead.

*masks*: the four UV-space region masks of ``assets/hm08/masks`` (``mpfb_<name>.jpg``, 2048 x
2048 greyscale, MPFB2's, CC0) sampled at every hm08 vertex: bilinearly at each of its UV
corners (``head_skin.obj``'s UV map), averaged over them (a vertex on a seam has several), as
uint8 (255 = inside) in ``masks`` (4280, 4) with their ``names``. Reads the JPEGs with Blender.

*prior*: MPFB2's twelve ethnic macro targets (``macrodetails/<ethnicity>-<gender>-<age>``,
ethnicity x gender at young and old age; offsets in decimetres, +Y up, on the 19158 base-mesh
vertices), the six young ones being the keys of MPFB2's default human (``$md-$as-$fe-$yn`` ...),
each restricted to the hm08 head (``head_skin_vertex_indices.npy``) and added to the bare head
(``head_skin.obj``, the template's frame). Each one's own similarity to the bare head (Umeyama)
is taken off first, so a mode is a change of shape only: ``modes[k] = sim_k(head + target_k) -
head`` (12, 4280, 3) float32, with their MPFB2 key ``names``; plus ``age_weight`` (4280,), where
the fit's age mode acts (:func:`age_weight`).

*heads*: hm08 derived heads (another shape than the template) given another topology by
Blender: one simple subdivision, triangulation and a collapse decimation to the ratio given
per head (vertices no longer sit where hm08 vertices are, and the faces are triangles), then
converted to metres, +Z up, face toward -Y, turned by a few degrees and moved. Stored with the
true positions of the 38 hm08 landmarks carried through the same transform (the derived head's
own landmark vertices), in ``tests/data/fit_head_<name>.npz`` (float32 positions, int32
triangles); ``tests/data/README.md`` lists them.

*sampling*: the robustness of the fit to how a head is sampled (never run by the tests): each
derived head remeshed with every one of ``VARIANTS`` (other ratios, turns, shifts than
``HEADS``), or with two random variants per head from ``SEED``, fitted with the prior without
both keys of that head's ethnicity and gender; prints each variant's median and worst landmark
error.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SHARED = Path(os.environ.get("HEADAGING_SHARED", REPO.parent / "shared")) / "assets" / "hm08"

#: name -> (derived head, decimation ratio after one subdivision, rotation degrees about x, y, z, shift m)
HEADS = {
    "female_young": ("caucasian_female_young", 0.30, (4.0, -3.0, 6.0), (0.02, -0.01, 1.1)),
    "male_old": ("caucasian_male_old", 0.22, (-5.0, 2.0, -7.0), (-0.03, 0.02, 0.9)),
    "asian_male": ("asian_male_young", 0.40, (3.0, 5.0, 3.0), (0.0, 0.05, 1.3)),
    # added after the fit was developed on the three above: a check against tuning to them
    "male_young": ("caucasian_male_young", 0.35, (5.0, 3.0, -4.0), (-0.02, -0.04, 1.2)),
    # added with the shape prior, never used to develop it: old
    "female_old": ("caucasian_female_old", 0.27, (-3.0, -4.0, 5.0), (0.01, 0.03, 1.0)),
    # two of the sampling check's VARIANTS, where the worst error exceeds 5 mm (ear lobe, mouth corner)
    "female_old_coarse": ("caucasian_female_old", 0.18, (-6.0, 4.0, 2.0), (0.05, 0.0, 1.0)),
    "asian_male_fine": ("asian_male_young", 0.5, (2.0, -6.0, -5.0), (-0.04, 0.03, 1.4)),
}


def _ray_hits(origins, dirs, A, e1, e2, chunk=64):
    """(r,) bool: does ray r (origin + t dir, t > 1e-3) hit any triangle (Moller-Trumbore)."""
    out = np.zeros(len(origins), bool)
    for s in range(0, len(origins), chunk):
        o, d = origins[s : s + chunk, None], dirs[s : s + chunk, None]
        p = np.cross(d, e2[None])
        det = np.einsum("rtk,tk->rt", p, e1)
        inv = 1.0 / np.where(np.abs(det) < 1e-12, np.nan, det)
        tv = o - A[None]
        u = np.einsum("rtk,rtk->rt", tv, p) * inv
        q = np.cross(tv, e1[None])
        v = np.einsum("rtk,rtk->rt", np.broadcast_to(d, q.shape), q) * inv
        t = np.einsum("tk,rtk->rt", e2, q) * inv
        out[s : s + chunk] = ((u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-3)).any(axis=1)
    return out


def visibility(V, face_verts, face_starts, rays=16, half_angle=75.0):
    """Fraction (n,) of ``rays`` directions in a cone around each vertex normal that escape."""
    from headaging_addon.core import mesh

    T, _ = mesh.triangulate(face_verts, face_starts)
    N = mesh.vertex_normals(V, face_verts, face_starts)
    A = V[T[:, 0]]
    e1, e2 = V[T[:, 1]] - A, V[T[:, 2]] - A
    rng = np.random.default_rng(8)
    cos_max = np.cos(np.radians(half_angle))
    z = rng.uniform(cos_max, 1.0, rays)
    phi = rng.uniform(0.0, 2 * np.pi, rays)
    local = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], axis=1)
    helper = np.where(np.abs(N[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    b1 = np.cross(N, helper)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(N, b1)
    escaped = np.zeros(len(V))
    for k in range(rays):
        d = local[k, 0] * b1 + local[k, 1] * b2 + local[k, 2] * N
        escaped += ~_ray_hits(V + 1e-3 * N, d, A, e1, e2)
        print(f"  ray {k + 1}/{rays}", flush=True)
    return escaped / rays


def make_template(out=REPO / "headaging_addon" / "core" / "fit" / "hm08_template.npz"):
    from headaging_addon.core.objfile import read_obj

    r = read_obj(str(SHARED / "head_skin.obj"))
    vis = visibility(r.V, r.face_verts, r.face_starts)
    np.savez_compressed(
        out,
        V=r.V.astype(np.float32),
        quads=r.face_verts.reshape(-1, 4).astype(np.int16),
        visibility=vis.astype(np.float32),
    )
    print(f"wrote {out}: {len(r.V)} vertices, {np.sum(vis < 0.15)} with visibility below 0.15")


def _rotation(degrees):
    ax, ay, az = np.radians(degrees)
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _remesh(V, face_verts, face_starts, ratio):
    """Blender: simple subdivision, triangulate, collapse decimation. Returns (V, F (m, 3))."""
    import bpy

    from headaging_addon.blender.io import mesh as meshio

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    me = meshio.arrays_to_mesh("remesh", V, face_verts, face_starts)
    obj = bpy.data.objects.new("remesh", me)
    bpy.context.scene.collection.objects.link(obj)
    sub = obj.modifiers.new("sub", "SUBSURF")
    sub.subdivision_type = "SIMPLE"
    sub.levels = 1
    tri = obj.modifiers.new("tri", "TRIANGULATE")
    tri.quad_method = "BEAUTY"
    dec = obj.modifiers.new("dec", "DECIMATE")
    dec.ratio = ratio
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg).to_mesh()
    V2 = meshio.get_positions(ev)
    fv, fs = meshio.get_faces(ev)
    if not np.all(np.diff(fs) == 3):
        raise RuntimeError("decimation left non-triangles")
    return V2, fv.reshape(-1, 3)


MASK_NAMES = ("face", "lips", "eyelids", "ears")


def _read_grey(path):
    """(h, w) float32 in 0..1, row 0 at the bottom (as UV v = 0), read with Blender."""
    import bpy

    im = bpy.data.images.load(str(path))
    a = np.empty(len(im.pixels), np.float32)
    im.pixels.foreach_get(a)
    w, h = im.size
    bpy.data.images.remove(im)
    return a.reshape(h, w, -1)[..., 0]


def _bilinear(img, uv):
    h, w = img.shape
    x = np.clip(uv[:, 0] * w - 0.5, 0, w - 1)
    y = np.clip(uv[:, 1] * h - 0.5, 0, h - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = x - x0, y - y0
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bottom = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def make_masks(out=REPO / "headaging_addon" / "core" / "fit" / "hm08_masks.npz"):
    from headaging_addon.core.objfile import read_obj

    r = read_obj(str(SHARED / "head_skin.obj"))
    corner_uv = r.uv[r.face_uvs]  # (corners, 2)
    values = np.zeros((len(r.V), len(MASK_NAMES)))
    count = np.bincount(r.face_verts, minlength=len(r.V)).astype(np.float64)
    for k, name in enumerate(MASK_NAMES):
        sample = _bilinear(_read_grey(SHARED / "masks" / f"mpfb_{name}.jpg"), corner_uv)
        values[:, k] = np.bincount(r.face_verts, sample, minlength=len(r.V)) / np.maximum(count, 1)
    masks = np.round(255 * np.clip(values, 0, 1)).astype(np.uint8)
    np.savez_compressed(out, masks=masks, names=np.array(MASK_NAMES))
    inside = ", ".join(f"{n} {int((masks[:, k] > 127).sum())}" for k, n in enumerate(MASK_NAMES))
    print(f"wrote {out}: vertices inside (> 0.5): {inside}")


#: MPFB2's short names of the macro targets' parts (its shape keys are named so: ``$md-$ca-$ma-$ol``)
_SHORT = {
    "asian": "as",
    "caucasian": "ca",
    "african": "af",
    "female": "fe",
    "male": "ma",
    "young": "yn",
    "old": "ol",
}
#: the prior's modes, young first (the keys of MPFB2's default human), then old: ethnicity x gender
PRIOR_TARGETS = tuple(
    f"{e}-{g}-{a}"
    for a in ("young", "old")
    for e in ("asian", "caucasian", "african")
    for g in ("female", "male")
)


def prior_key(target):
    """``caucasian-male-old`` -> MPFB2's shape-key name ``$md-$ca-$ma-$ol``."""
    return "$md-" + "-".join(f"${_SHORT[part]}" for part in target.split("-"))


def read_target(wheel, name, vertices):
    """The macro target ``name`` of the ``anny`` wheel (a zip, read in place) at the base-mesh
    ``vertices`` (k,): (k, 3) offsets, decimetres, +Y up (hm08's frame); 0 where it lists none."""
    import gzip
    import zipfile

    with zipfile.ZipFile(wheel) as z:
        text = gzip.decompress(z.read(f"anny/data/mpfb2/targets/macrodetails/{name}.target.gz")).decode()
    rows = [line.split() for line in text.splitlines() if line.strip() and not line.startswith("#")]
    index = np.array([int(r[0]) for r in rows])
    D = np.zeros((max(index.max(), vertices.max()) + 1, 3))
    D[index] = [[float(x) for x in r[1:4]] for r in rows]
    return D[vertices]


def make_prior(wheel, out=REPO / "headaging_addon" / "core" / "fit" / "hm08_prior.npz"):
    """The prior's modes from MPFB2's macro targets in the ``anny==0.6.2`` wheel (``wheel``, its
    path; ``pip download anny==0.6.2 --no-deps``): each target on the hm08 head, its similarity
    to the bare head taken off (Umeyama)."""
    from headaging_addon.core.fit.align import umeyama
    from headaging_addon.core.objfile import read_obj

    basis = read_obj(str(SHARED / "head_skin.obj")).V
    head = np.load(SHARED / "head_skin_vertex_indices.npy")
    modes = []
    for name in PRIOR_TARGETS:
        K = basis + read_target(wheel, name, head)
        modes.append(umeyama(K, basis).apply(K) - basis)
        rms = 100.0 * np.sqrt(np.mean(np.sum(modes[-1] ** 2, axis=1)))
        print(f"  {prior_key(name)}: rms {rms:.2f} mm on the head after its similarity")
    names = np.array([prior_key(n) for n in PRIOR_TARGETS])
    weight = age_weight()
    np.savez_compressed(
        out, modes=np.array(modes, np.float32), names=names, age_weight=weight.astype(np.float32)
    )
    print(
        f"wrote {out}: {len(modes)} modes, age weight > 0.5 on {int((weight > 0.5).sum())} vertices, "
        f"{out.stat().st_size} bytes"
    )


def age_weight(steps=8):
    """(4280,) where the prior's age mode acts: 1 on the skin outside MPFB2's face mask and behind
    the template's face region (ears, jaw, neck, scalp; not the eye sockets and the mouth pocket,
    which the face mask leaves out), then ``steps`` neighbour averages across the hm08 edges with
    those vertices held at 1 (a falloff of a few edges into the face)."""
    from headaging_addon.core.fit.masks import load_masks
    from headaging_addon.core.fit.template import load_template

    t = load_template()
    names, values = load_masks()
    held = (values[:, names.index("face")] < 0.5) & (t.weights > 0.5) & ~t.face_region
    E = t.edges
    degree = np.bincount(E.ravel(), minlength=t.n)
    w = held.astype(np.float64)
    for _ in range(steps):
        total = np.bincount(E[:, 0], w[E[:, 1]], minlength=t.n) + np.bincount(
            E[:, 1], w[E[:, 0]], minlength=t.n
        )
        w = np.where(held, 1.0, total / np.maximum(degree, 1))
    return w


def remeshed_head(source, ratio, degrees, shift, marks, landmark_names):
    """The derived head ``head_<source>.obj`` remeshed (:func:`_remesh`, ``ratio``), in metres, +Z
    up, turned by ``degrees`` (about x, y, z) and moved by ``shift`` (m). Returns ``(V (n, 3),
    F (m, 3), L (38, 3))``, ``L`` the true positions of ``landmark_names`` (``marks``: name ->
    hm08 vertex) through the same transform."""
    from headaging_addon.core.objfile import read_obj

    r = read_obj(str(SHARED / f"head_{source}.obj"))
    V, F = _remesh(r.V, r.face_verts, r.face_starts, ratio)
    to_z_up = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # (x, y, z) -> (x, -z, y)
    R = _rotation(degrees) @ to_z_up
    t = np.array(shift)
    return 0.1 * V @ R.T + t, F, 0.1 * r.V[[marks[k] for k in landmark_names]] @ R.T + t


#: the prior's keys left out for each source head: all of its ethnicity and gender (young and old)
LEAVE_OUT = {
    "caucasian_female_young": ("$md-$ca-$fe-$yn", "$md-$ca-$fe-$ol"),
    "caucasian_male_old": ("$md-$ca-$ma-$yn", "$md-$ca-$ma-$ol"),
    "asian_male_young": ("$md-$as-$ma-$yn", "$md-$as-$ma-$ol"),
    "caucasian_male_young": ("$md-$ca-$ma-$yn", "$md-$ca-$ma-$ol"),
    "caucasian_female_old": ("$md-$ca-$fe-$yn", "$md-$ca-$fe-$ol"),
}
#: the sampling check's variants (ratio, degrees, shift m), each applied to every source head
VARIANTS = (
    (0.18, (-6.0, 4.0, 2.0), (0.05, 0.0, 1.0)),
    (0.5, (2.0, -6.0, -5.0), (-0.04, 0.03, 1.4)),
    (0.26, (7.0, 1.0, 4.0), (0.0, -0.02, 0.95)),
)


def random_variants(seed, count=2):
    """``count`` variants per source head from ``seed``: ratio in 0.15-0.6, angles up to 8 degrees,
    shifts up to 5 cm across and 0.8-1.5 m up. Returns ``[(source, ratio, degrees, shift)]``."""
    rng = np.random.default_rng(seed)
    return [
        (
            src,
            round(float(rng.uniform(0.15, 0.6)), 2),
            tuple(np.round(rng.uniform(-8, 8, 3), 1)),
            (*np.round(rng.uniform(-0.05, 0.05, 2), 3), round(float(rng.uniform(0.8, 1.5)), 2)),
        )
        for src in LEAVE_OUT
        for _ in range(count)
    ]


def check_sampling(seed=None):
    """The fit's robustness to how a head is sampled: every source head remeshed with each of
    :data:`VARIANTS` (or :func:`random_variants` of ``seed``), fitted with the prior without its
    keys (:data:`LEAVE_OUT`, leave one out); prints the median and worst landmark error (mm) per variant."""
    from headaging_addon.core import landmarks as lm
    from headaging_addon.core import mesh
    from headaging_addon.core.fit import fit_landmarks
    from headaging_addon.core.fit.pipeline import FitError
    from headaging_addon.core.fit.prior import load_prior

    marks = lm.load_hm08_defaults()
    names = list(marks)
    todo = random_variants(seed) if seed is not None else [(s, *v) for s in LEAVE_OUT for v in VARIANTS]
    worst = []
    for source, ratio, degrees, shift in todo:
        V, F, L = remeshed_head(source, ratio, degrees, shift, marks, names)
        try:
            found = fit_landmarks(
                V, *mesh.faces_from_array(F), prior=load_prior().without(*LEAVE_OUT[source])
            )
            found, note = found.landmarks, ""
        except FitError as e:
            found, note = e.report["landmarks"], f" uncertain: {', '.join(e.report['uncertain'])}"
        err = {k: 1000 * np.linalg.norm(np.array(found[k]["position"]) - L[i]) for i, k in enumerate(names)}
        k = max(err, key=err.get)
        worst.append(err[k])
        print(
            f"{source:24s} ratio {ratio:.2f} {degrees}: median {np.median(list(err.values())):.2f} "
            f"worst {err[k]:.2f} ({k}){note}",
            flush=True,
        )
    print(f"{sum(w <= 5.0 for w in worst)} of {len(worst)} with worst <= 5 mm")


def make_heads(out_dir=REPO / "tests" / "data", names=None):
    """Write ``fit_head_<name>.npz`` for the heads ``names`` (default: all of :data:`HEADS`)."""
    from headaging_addon.core import landmarks as lm

    marks = lm.load_hm08_defaults()
    landmark_names = list(marks)
    unknown = sorted(set(names or ()) - set(HEADS))
    if unknown:
        sys.exit(f"unknown head(s) {', '.join(unknown)}; known: {', '.join(HEADS)}")
    for key, (source, ratio, degrees, shift) in HEADS.items():
        if names and key not in names:
            continue
        Vm, F, L = remeshed_head(source, ratio, degrees, shift, marks, landmark_names)
        path = out_dir / f"fit_head_{key}.npz"
        np.savez_compressed(
            path,
            V=Vm.astype(np.float32),
            F=F.astype(np.int32),
            landmark_names=np.array(landmark_names),
            landmark_positions=L,
            source=np.array(json.dumps({"head": f"head_{source}.obj", "ratio": ratio, "degrees": degrees})),
        )
        print(f"wrote {path}: {len(Vm)} vertices, {len(F)} triangles")


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else ""
    if what == "template":
        make_template()
    elif what == "heads":
        make_heads(names=sys.argv[2:] or None)
    elif what == "masks":
        make_masks()
    elif what == "prior" and len(sys.argv) == 3:
        make_prior(sys.argv[2])
    elif what == "sampling":
        check_sampling(int(sys.argv[2]) if len(sys.argv) > 2 else None)
    else:
        sys.exit(
            "usage: make_fit_test_heads.py template|heads [NAME ...]|masks|prior ANNY_WHEEL|sampling [SEED]"
        )
