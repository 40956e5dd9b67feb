"""*Wrinkles as Maps* in Blender: images and nodes in the head's material, strength driven by the
age, saved and reloaded, Clear removing exactly what was added (real bpy, real .blend files)."""

from pathlib import Path

import numpy as np
import pytest

from headaging_addon.core.errors import HeadagingError

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_blends" / "hm08_head.blend"


def _head_with_wrinkles(bpy, tmp_path, names=("forehead 2", "nasolabial L")):
    from headaging_addon.blender.io import mesh as meshio
    from headaging_addon.blender.services import wrinkles as ws
    from headaging_addon.core import landmarks as lm
    from headaging_addon.core.wrinkles import presets as wp

    bpy.ops.wm.open_mainfile(filepath=str(SAMPLE))
    path = tmp_path / "head.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    head = bpy.data.objects["Head"]
    V = meshio.get_positions(head.data)
    found, _ = wp.preset_wrinkles(V, meshio.get_normals(head.data), lm.load_hm08_defaults(), "female")
    for w in found:
        if w.name in names:
            ws.add_wrinkle(
                head,
                V[w.vertices],
                vertices=w.vertices,
                name=w.name,
                depth=w.depth,
                width=w.width,
                taper=w.taper,
            )
    return head, path


def _state(bpy, head):
    mat = head.active_material
    tree = mat.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    drivers = tree.animation_data.drivers if tree.animation_data else []
    link = bsdf.inputs["Normal"].links[0].from_node.name if bsdf.inputs["Normal"].is_linked else None
    return {
        "nodes": sorted(n.name for n in tree.nodes),
        "links": sorted(
            (lk.from_node.name, lk.from_socket.identifier, lk.to_node.name, lk.to_socket.identifier)
            for lk in tree.links
        ),
        "images": sorted(i.name for i in bpy.data.images),
        "materials": sorted(m.name for m in bpy.data.materials),
        "drivers": len(drivers),
        "normal_from": link,
        "method": mat.displacement_method,
        # (Blender 4.5 also lists the add-on's property groups among the ID properties)
        "props": [k for k in (*head.keys(), *mat.keys()) if k == "headaging_maps"],
    }


def _strength(head):
    node = head.active_material.node_tree.nodes["Headaging Maps Normal Map"]
    return node.inputs["Strength"].default_value


def test_maps_mode_packs_drives_survives_reload_and_clears_exactly(fresh_blend, tmp_path):
    from headaging_addon.blender.services import age as age_service
    from headaging_addon.blender.services import maps as ms

    bpy = fresh_blend
    head, path = _head_with_wrinkles(bpy, tmp_path)
    before = _state(bpy, head)
    n_verts = len(head.data.vertices)
    report = ms.apply_maps(head, size=512, pack=True)
    assert len(head.data.vertices) == n_verts  # no refinement
    assert report["packed"] and report["tiles"] == [1001]
    after = _state(bpy, head)
    assert after["normal_from"] == "Headaging Maps Normal Map" and after["drivers"] == 1
    images = [bpy.data.images[n] for n in report["images"]]
    assert all(img.packed_file is not None and img.colorspace_settings.name == "Non-Color" for img in images)
    # the age drives the strength: 0 at the modelled age, 1 at 90, linear between
    base = head.headaging_age.base_age
    for years, want in ((base, 0.0), (90.0, 1.0), ((base + 90.0) / 2, 0.5)):
        age_service.set_age(head, years)
        bpy.context.view_layer.update()
        assert _strength(head) == pytest.approx(want, abs=1e-5)
    pixels = np.empty(512 * 512 * 4, np.float32)
    images[1].pixels.foreach_get(pixels)
    assert np.abs(pixels.reshape(-1, 4)[:, :3] - [0.5, 0.5, 1.0]).max() > 0.05  # wrinkles in the normal map
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    head = bpy.data.objects["Head"]
    assert _state(bpy, head) == after
    reloaded = np.empty_like(pixels)
    bpy.data.images[report["images"][1]].pixels.foreach_get(reloaded)
    assert np.array_equal(reloaded, pixels)
    age_service.set_age(head, 90.0)
    bpy.context.view_layer.update()
    assert _strength(head) == pytest.approx(1.0, abs=1e-5)
    ms.clear_maps(head)
    assert _state(bpy, head) == before
    assert not ms.has_maps(head)


def test_bump_and_displacement_beside_the_blend_restore_what_they_replaced(fresh_blend, tmp_path):
    from headaging_addon.blender.services import maps as ms

    bpy = fresh_blend
    head, path = _head_with_wrinkles(bpy, tmp_path, ("forehead 2",))
    tree = head.active_material.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    own = tree.nodes.new("ShaderNodeNormalMap")
    own.name = "Artist Normal"
    tree.links.new(own.outputs["Normal"], bsdf.inputs["Normal"])
    before = _state(bpy, head)
    report = ms.apply_maps(head, size=256, pack=False, shading="BUMP", displace=True)
    assert not report["packed"]
    for name in report["images"]:
        img = bpy.data.images[name]
        assert img.packed_file is None and img.filepath.startswith("//")
        assert Path(bpy.path.abspath(img.filepath)).is_file()
    state = _state(bpy, head)
    assert state["normal_from"] == "Headaging Maps Bump" and state["method"] == "DISPLACEMENT"
    assert state["drivers"] == 2  # bump strength and displacement scale
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    assert out.inputs["Displacement"].links[0].from_node.name == "Headaging Maps Displacement"
    ms.clear_maps(head)
    assert _state(bpy, head) == before


def test_maps_mode_refuses_without_wrinkles_or_on_refined_geometry(fresh_blend, tmp_path):
    from headaging_addon.blender.services import maps as ms
    from headaging_addon.blender.services import wrinkles as ws

    bpy = fresh_blend
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLE))
    head = bpy.data.objects["Head"]
    before = _state(bpy, head)
    with pytest.raises(HeadagingError, match="no enabled wrinkles"):
        ms.apply_maps(head, size=256, pack=True)
    assert _state(bpy, head) == before
    head, _ = _head_with_wrinkles(bpy, tmp_path, ("forehead 2",))
    ws.apply_aging(head)
    before = _state(bpy, head)
    with pytest.raises(HeadagingError, match="Clear Aging first"):
        ms.apply_maps(head, size=256, pack=True)
    assert _state(bpy, head) == before
    with pytest.raises(HeadagingError, match="nothing to clear"):
        ms.clear_maps(head)


def test_operators_run_in_blender(fresh_blend, tmp_path):
    from headaging_addon.blender.services import maps as ms

    bpy = fresh_blend
    head, _ = _head_with_wrinkles(bpy, tmp_path, ("forehead 2",))
    bpy.context.view_layer.objects.active = head
    assert bpy.ops.headaging.bake_maps(size="512") == {"FINISHED"}
    assert ms.has_maps(head)
    assert bpy.ops.headaging.clear_maps() == {"FINISHED"}
    assert not ms.has_maps(head)


def _height_pixels(bpy, report):
    img = bpy.data.images[report["images"][0]]
    pixels = np.empty(img.size[0] * img.size[1] * img.channels, np.float32)
    img.pixels.foreach_get(pixels)
    return pixels


def test_maps_bake_each_age_head_line_once_at_its_young_width(fresh_blend, tmp_path):
    """Age Head keeps a line at two widths, the old-width entry naming the young one in
    ``old_width_of``; the maps take the young one alone, so a line baked with its twin gives the same
    height map as without it, whatever the twin is called. A wider copy that is not marked is a
    wrinkle of its own, even under the name Age Head would give a twin."""
    from headaging_addon.blender.services import maps as ms
    from headaging_addon.blender.services import wrinkles as ws

    bpy = fresh_blend
    head, _ = _head_with_wrinkles(bpy, tmp_path, ("forehead 2",))
    alone = ms.apply_maps(head, size=256, pack=True)
    young = _height_pixels(bpy, alone)
    ms.clear_maps(head)
    w = head.headaging_wrinkles.items["forehead 2"]
    vertices = [p.vertex for p in w.points]
    V = np.array([tuple(p.co) for p in w.points])
    twin = dict(vertices=vertices, depth=w.depth, width=1.5 * w.width, old_width_of="forehead 2")
    ws.add_wrinkle(head, V, name="forehead 2 old shape", **twin)  # renamed by the user: still a twin
    both = ms.apply_maps(head, size=256, pack=True)
    assert [r["name"] for r in both["wrinkles"]] == ["forehead 2"]
    assert np.array_equal(_height_pixels(bpy, both), young)
    ms.clear_maps(head)
    ws.remove_wrinkle(head)
    ws.add_wrinkle(head, V, vertices=vertices, name="forehead 2 wide", depth=w.depth, width=1.5 * w.width)
    third = ms.apply_maps(head, size=256, pack=True)
    assert len(third["wrinkles"]) == 2
    assert not np.array_equal(_height_pixels(bpy, third), young)


def test_earlier_files_old_width_entries_are_marked_on_load(fresh_blend, tmp_path):
    """A file from a version that told Age Head's old-width entries by name alone (``<line> wide``
    in a preset group, the young line's vertices) gets ``old_width_of`` set when it is opened; an
    entry of that name with other vertices, or outside a preset group, is left alone."""
    from headaging_addon.blender.services import wrinkles as ws

    bpy = fresh_blend
    head, path = _head_with_wrinkles(bpy, tmp_path, ("forehead 2",))
    w = head.headaging_wrinkles.items["forehead 2"]
    w.group = "preset forehead 2"
    vertices = [p.vertex for p in w.points]
    V = np.array([tuple(p.co) for p in w.points])
    kw = dict(depth=w.depth, width=1.5 * w.width)
    ws.add_wrinkle(head, V, vertices=vertices, name="forehead 2 wide", group="preset forehead 2 wide", **kw)
    ws.add_wrinkle(head, V, vertices=vertices, name="x", group="preset x", **kw)
    ws.add_wrinkle(head, V, vertices=vertices, name="x wide", group="preset x wide", **kw)
    head.headaging_wrinkles.items["x wide"].points[0].vertex = vertices[1]  # another line
    ws.add_wrinkle(head, V, vertices=vertices, name="y", **kw)
    ws.add_wrinkle(head, V, vertices=vertices, name="y wide", **kw)  # not a preset: the user's own
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    items = bpy.data.objects["Head"].headaging_wrinkles.items
    assert {i.name: i.old_width_of for i in items} == {
        "forehead 2": "", "forehead 2 wide": "forehead 2", "x": "", "x wide": "", "y": "", "y wide": "",
    }  # fmt: skip
