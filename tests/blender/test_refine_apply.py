"""Writing a refinement plan into a Blender mesh from arrays (blender/io/refinement.py), real bpy.

The sample head gets a UV map (it has one), a byte colour corner attribute, a float point
attribute, a vertex group, three materials, smooth/flat faces, a user FACE attribute and seams;
one narrow forehead wrinkle gives a plan that splits a few thousand edges across them.
"""

from pathlib import Path

import bpy  # noqa: F401  (bmesh is importable only once bpy is)

import numpy as np
import pytest

from headaging_addon.blender.io import mesh as meshio
from headaging_addon.blender.io import refinement as ra
from headaging_addon.core import mesh as cmesh
from headaging_addon.core.refine import plan as refine
from headaging_addon.core.refine.apply import kept_corners
from headaging_addon.core.wrinkles.plan import WrinkleSpec, plan_wrinkle_aging

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_blends" / "hm08_head.blend"
FOREHEAD = [1628, 251, 3724]


def _head(bpy):
    """The sample head (a repository file, so no fallback is needed)."""
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLE), load_ui=False)
    return bpy.data.objects["Head"]


def _read(mesh, name):
    return ra._read(mesh.attributes[name])


def _edges(mesh):
    return _read(mesh, ".edge_verts").astype(np.int64)


def _keys(E):
    return np.minimum(E[:, 0], E[:, 1]) * (1 << 32) + np.maximum(E[:, 0], E[:, 1])


def _weights(obj, name="ramp"):
    """(n,) weight of every vertex in the vertex group ``name`` (0 when not in it)."""
    g = obj.vertex_groups[name].index
    return np.array([next((e.weight for e in v.groups if e.group == g), 0.0) for v in obj.data.vertices])


@pytest.fixture
def dressed(fresh_blend):
    """``(obj, plan)``: the head with data on every domain, and a plan for one narrow wrinkle."""
    bpy = fresh_blend
    obj = _head(bpy)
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
    upper = np.flatnonzero(V[:, 2] > V[FOREHEAD[1], 2])  # cuts through the wrinkle band
    obj.vertex_groups.new(name="upper").add(upper.tolist(), 1.0, "REPLACE")
    spec = WrinkleSpec(name="f", points=None, vertices=FOREHEAD, depth=0.0005, width=0.004, taper=0.01)
    plan = plan_wrinkle_aging(V, fv, fs, [spec]).plan
    assert plan.n_new_verts > 500
    return obj, plan


def test_refined_mesh_carries_every_domain(fresh_blend, dressed):
    """What the plan says, domain by domain (checked against the bmesh implementation it replaced,
    commit 6c1de1c: identical vertices, faces, edges in order, corner/face/point data and weights)."""
    obj, plan = dressed
    me = obj.data
    V0 = meshio.get_positions(me)
    fv0, fs0 = meshio.get_faces(me)
    E0 = _edges(me)
    seam0 = _read(me, "uv_seam")[:, 0]
    uv0, col0, ramp0 = _read(me, "UVMap"), _read(me, "Col"), _read(me, "ramp")[:, 0]
    region0 = np.arange(len(fs0) - 1)
    w0, u0 = _weights(obj), _weights(obj, "upper")
    n = len(V0)

    ra.apply_plan(plan, obj)
    assert not me.validate(verbose=False)  # nothing for Blender to fix
    V2 = meshio.get_positions(me)
    fv2, fs2 = meshio.get_faces(me)
    want_fv, want_fs = refine.apply_faces(plan, fv0, fs0)
    np.testing.assert_array_equal(fv2, want_fv)
    np.testing.assert_array_equal(fs2, want_fs)
    np.testing.assert_array_equal(V2[:n], V0)
    np.testing.assert_allclose(V2[n:], plan.vert_weights @ V0, atol=1e-6)

    # corners: interpolated inside their source face (colours in linear values, stored as bytes)
    kept = len(kept_corners(plan, fs0))
    np.testing.assert_allclose(_read(me, "UVMap"), refine.apply_corner_data(plan, uv0, fs0), atol=1e-6)
    col2 = _read(me, "Col")
    np.testing.assert_array_equal(col2[:kept], col0[kept_corners(plan, fs0)])
    np.testing.assert_allclose(col2[kept:], plan.corner_weights @ col0, atol=0.01)
    # faces: from their source face; points and vertex groups: interpolated
    np.testing.assert_array_equal(_read(me, "region")[:, 0], refine.apply_face_data(plan, region0))
    for name, data in (("material_index", region0 % 3), ("sharp_face", region0 % 2 == 1)):
        np.testing.assert_array_equal(_read(me, name)[:, 0], refine.apply_face_data(plan, data), err_msg=name)
    np.testing.assert_allclose(_read(me, "ramp")[:, 0], refine.apply_vertex_data(plan, ramp0), atol=1e-6)
    w2 = _weights(obj)
    np.testing.assert_array_equal(w2[:n], w0)
    np.testing.assert_allclose(w2[n:], plan.vert_weights @ w0, atol=1e-6)
    u2 = _weights(obj, "upper")  # all 1.0 where set: the new vertices inside it are 1.0, the border ones less
    np.testing.assert_array_equal(u2[:n], u0)
    # (smooth placement overshoots a step in the weights; a vertex group clamps to [0, 1])
    np.testing.assert_allclose(u2[n:], np.clip(plan.vert_weights @ u0, 0.0, 1.0), atol=1e-6)
    assert 0 < np.sum(u2[n:] == 1.0) < plan.n_new_verts

    # edges: exactly those of the faces, each corner's edge joins it to the next corner,
    # the base edges still used first and in their order
    E2 = _edges(me)
    face_edges, _, _ = cmesh.unique_edges(fv2, fs2)
    assert len(E2) == len(face_edges)
    assert set(_keys(E2).tolist()) == set(_keys(np.asarray(face_edges)).tolist())
    ce2 = _read(me, ".corner_edge")[:, 0]
    nxt = np.arange(1, len(fv2) + 1)
    nxt[fs2[1:] - 1] = fs2[:-1]
    np.testing.assert_array_equal(_keys(E2[ce2]), _keys(np.stack([fv2, fv2[nxt]], axis=1)))
    in_base = np.isin(_keys(E2), _keys(E0))
    n_kept = int(in_base.sum())
    assert in_base[:n_kept].all()
    np.testing.assert_array_equal(E2[:n_kept], E0[np.isin(_keys(E0), _keys(E2))])

    # seams: kept edges keep theirs; the pieces of a split seam edge are seams, no other new edge is
    seam2 = _read(me, "uv_seam")[:, 0]
    np.testing.assert_array_equal(seam2[:n_kept], seam0[np.isin(_keys(E0), _keys(E2))])
    flat = np.zeros((len(V2), 3))  # where the plan puts new vertices before any smoothing
    flat[:n] = V0
    flat[plan.face_verts] = plan.corner_weights @ V0[fv0]
    new_edges = E2[n_kept:]
    split = ~np.isin(_keys(E0), _keys(E2)) & seam0
    assert split.sum() > 10
    pieces = np.zeros(len(new_edges), dtype=bool)
    for u, w in E0[split]:
        on = _on_segment(flat[new_edges[:, 0]], flat[u], flat[w])
        on &= _on_segment(flat[new_edges[:, 1]], flat[u], flat[w])
        length = np.linalg.norm(flat[new_edges[on, 1]] - flat[new_edges[on, 0]], axis=1).sum()
        assert length == pytest.approx(np.linalg.norm(flat[w] - flat[u]), rel=1e-9)  # covered end to end
        pieces |= on
    np.testing.assert_array_equal(seam2[n_kept:], pieces)


def _set_freestyle(me, edge_marks, face_marks):
    """Freestyle marks: BOOLEAN attributes in Blender 5.0, ``use_freestyle_mark`` in 4.5."""
    if "use_freestyle_mark" in bpy.types.MeshEdge.bl_rna.properties:
        me.edges.foreach_set("use_freestyle_mark", edge_marks)
        me.polygons.foreach_set("use_freestyle_mark", face_marks)
    else:
        me.attributes.new("freestyle_edge", "BOOLEAN", "EDGE").data.foreach_set("value", edge_marks)
        me.attributes.new("freestyle_face", "BOOLEAN", "FACE").data.foreach_set("value", face_marks)


def _get_freestyle(me):
    if "use_freestyle_mark" in bpy.types.MeshEdge.bl_rna.properties:
        e, f = np.zeros(len(me.edges), bool), np.zeros(len(me.polygons), bool)
        me.edges.foreach_get("use_freestyle_mark", e)
        me.polygons.foreach_get("use_freestyle_mark", f)
        return e, f
    return _read(me, "freestyle_edge")[:, 0], _read(me, "freestyle_face")[:, 0]


def test_freestyle_marks_follow_like_seams(fresh_blend, dressed):
    """Freestyle edge marks on the seam edges end up exactly where the seams do (pieces of a split
    edge keep the mark, edges inside an old face get none); face marks come from the source face.
    In 4.5 the marks are not attributes, so this checks their separate path."""
    obj, plan = dressed
    me = obj.data
    seam0 = _read(me, "uv_seam")[:, 0].astype(bool)
    faces0 = np.arange(len(me.polygons)) % 5 == 0
    _set_freestyle(me, seam0, faces0)
    ra.apply_plan(plan, obj)
    edges2, faces2 = _get_freestyle(me)
    assert edges2.sum() > seam0.sum()  # split marked edges give more marked pieces
    np.testing.assert_array_equal(edges2, _read(me, "uv_seam")[:, 0].astype(bool))
    np.testing.assert_array_equal(faces2, refine.apply_face_data(plan, faces0))


def _on_segment(x, u, w, tol=1e-9):
    """(t,) True where the points ``x`` (t, 3) lie on the segment u-w."""
    d = w - u
    t = (x - u) @ d / (d @ d)
    gap = np.linalg.norm(x - (u + t[:, None] * d), axis=1)
    return (gap <= tol * np.linalg.norm(d)) & (t >= -tol) & (t <= 1 + tol)


def test_custom_normals_follow(fresh_blend, dressed):
    obj, plan = dressed
    me = obj.data
    V = meshio.get_positions(me)
    fv, fs = meshio.get_faces(me)
    N = cmesh.vertex_normals(V, fv, fs) + np.array([0.3, 0.0, 0.0])  # tilted: unlike the automatic ones
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    me.normals_split_custom_set_from_vertices(N.astype(np.float32))
    before = _corner_normals(me)
    ra.apply_plan(plan, obj)
    assert me.has_custom_normals
    after = _corner_normals(me)
    kept = kept_corners(plan, fs)
    np.testing.assert_allclose(after[: len(kept)], before[kept], atol=1e-2)  # int16 fan-space encoding
    want = plan.corner_weights @ before
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    np.testing.assert_allclose(after[len(kept) :], want, atol=1e-2)


def _corner_normals(me):
    buf = np.empty(len(me.loops) * 3, dtype=np.float32)
    me.corner_normals.foreach_get("vector", buf)
    return buf.reshape(-1, 3).astype(np.float64)
