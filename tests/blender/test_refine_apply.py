"""Writing a refinement plan into a Blender mesh from arrays (blender/refine_apply.py), real bpy.

The sample head gets a UV map (it has one), a byte colour corner attribute, a float point
attribute, a vertex group, three materials, smooth/flat faces, a user FACE attribute and seams;
one narrow forehead wrinkle gives a plan that splits a few thousand edges across them.
"""

from pathlib import Path

import bpy  # noqa: F401  (bmesh is importable only once bpy is)
import numpy as np
import pytest

from headaging_addon.blender import meshio
from headaging_addon.blender import refine_apply as ra
from headaging_addon.core import mesh as cmesh
from headaging_addon.core import refine
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.wrinkles import WrinkleSpec, plan_wrinkle_aging

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_blends" / "hm08_head.blend"
FOREHEAD = [1628, 251, 3724]


def _head(bpy, hm08_dir):
    if SAMPLE.exists():
        bpy.ops.wm.open_mainfile(filepath=str(SAMPLE), load_ui=False)
        return bpy.data.objects["Head"]
    r = read_obj(str(hm08_dir / "head_skin.obj"))
    V = np.stack([r.V[:, 0], -r.V[:, 2], r.V[:, 1]], axis=1) * 0.1
    mesh = meshio.arrays_to_mesh("Head", V, r.face_verts, r.face_starts, uvs={"UVMap": r.corner_uvs()})
    obj = bpy.data.objects.new("Head", mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _read(mesh, name):
    return ra._read(mesh.attributes[name])


def _edges(mesh):
    return _read(mesh, ".edge_verts").astype(np.int64)


def _keys(E):
    return np.minimum(E[:, 0], E[:, 1]) * (1 << 32) + np.maximum(E[:, 0], E[:, 1])


def _weights(obj):
    """(n,) weight of every vertex in the object's only vertex group (0 when not in it)."""
    return np.array([v.groups[0].weight if len(v.groups) else 0.0 for v in obj.data.vertices])


@pytest.fixture
def dressed(fresh_blend, hm08_dir):
    """``(obj, plan)``: the head with data on every domain, and a plan for one narrow wrinkle."""
    bpy = fresh_blend
    obj = _head(bpy, hm08_dir)
    me = obj.data
    V = meshio.get_positions(me)
    fv, fs = meshio.get_faces(me)
    m, k = len(fs) - 1, len(fv)
    for i in range(3):
        me.materials.append(bpy.data.materials.new(f"M{i}"))
    me.polygons.foreach_set("material_index", (np.arange(m) % 3).astype(np.int32))
    me.polygons.foreach_set("use_smooth", np.arange(m) % 2 == 0)
    me.attributes.new("region", "INT", "FACE").data.foreach_set("value", np.arange(m, dtype=np.int32))
    rng = np.random.default_rng(0)
    col = me.color_attributes.new("Col", "BYTE_COLOR", "CORNER")
    col.data.foreach_set("color", rng.random(k * 4).astype(np.float32))
    me.attributes.new("ramp", "FLOAT", "POINT").data.foreach_set("value", V[:, 0].astype(np.float32))
    E = _edges(me)
    seam = np.arange(len(E)) % 3 == 0  # every third edge: many of the split ones among them
    me.edges.foreach_set("use_seam", seam)
    group = obj.vertex_groups.new(name="ramp")
    for i, w in enumerate((0.1 + 0.9 * (V[:, 0] - V[:, 0].min()) / np.ptp(V[:, 0])).tolist()):
        group.add([i], w, "REPLACE")
    spec = WrinkleSpec(name="f", points=None, vertices=FOREHEAD, depth=0.0005, width=0.004, taper=0.01)
    plan = plan_wrinkle_aging(V, fv, fs, [spec]).plan
    assert plan.n_new_verts > 1000
    return obj, plan


def test_same_result_as_the_bmesh_path(fresh_blend, dressed):
    bpy = fresh_blend
    obj, plan = dressed
    old = bpy.data.objects.new("Old", obj.data.copy())  # the mesh carries the group names and weights
    bpy.context.scene.collection.objects.link(old)
    E0 = _edges(obj.data)
    seam0 = _read(obj.data, "uv_seam")[:, 0]
    V0 = meshio.get_positions(obj.data)
    fv0, _ = meshio.get_faces(obj.data)
    ra.apply_plan_bmesh(plan, old.data)
    ra.apply_plan(plan, obj)
    a, b = obj.data, old.data
    assert (len(a.vertices), len(a.edges), len(a.loops), len(a.polygons)) == (
        len(b.vertices), len(b.edges), len(b.loops), len(b.polygons))
    for name in ("position", ".corner_vert", ".corner_edge", ".edge_verts", "UVMap", "Col", "ramp",
                 "material_index", "sharp_face", "region"):
        np.testing.assert_array_equal(_read(a, name), _read(b, name), err_msg=name)
    np.testing.assert_array_equal(_weights(obj), _weights(old))
    assert [m.name for m in a.materials] == [m.name for m in b.materials]
    assert not a.validate(verbose=False)

    # seams: kept edges keep theirs; halves of a split seam edge are seams too (bmesh left them unmarked)
    seam_a, seam_b = _read(a, "uv_seam")[:, 0], _read(b, "uv_seam")[:, 0]
    E2 = _edges(a)
    in_base = np.isin(_keys(E2), _keys(E0))
    kept = int(in_base.sum())
    assert in_base[:kept].all()  # kept base edges first, in their order
    np.testing.assert_array_equal(E2[:kept], E0[np.isin(_keys(E0), _keys(E2))])
    differ = np.flatnonzero(seam_a != seam_b)
    assert len(differ) and differ.min() >= kept and seam_a[differ].all()
    # each new seam lies along a base seam edge: checked on the flat positions (the plan may place
    # new vertices on curves through the old faces; its corner weights give their flat place)
    flat = np.zeros((len(a.vertices), 3))
    flat[: len(V0)] = V0
    flat[plan.face_verts] = plan.corner_weights @ V0[fv0]
    u, w = flat[E0[seam0, 0]], flat[E0[seam0, 1]]
    for i in differ:
        p, q = flat[E2[i]]
        t_p, t_q = (_along(x, u, w) for x in (p, q))
        assert np.any((t_p >= -1e-9) & (t_q >= -1e-9)), f"new seam edge {i} is not on a base seam"


def _along(x, u, w):
    """Where ``x`` is on each segment u-w: its parameter in [0, 1], or -1 when off the segment."""
    d = w - u
    t = np.einsum("ij,ij->i", x - u, d) / np.einsum("ij,ij->i", d, d)
    off = np.linalg.norm(x - (u + t[:, None] * d), axis=1) > 1e-9 * np.linalg.norm(d, axis=1) + 1e-12
    return np.where(off | (t < -1e-9) | (t > 1 + 1e-9), -1.0, t)
