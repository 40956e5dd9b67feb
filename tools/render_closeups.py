"""Close-up renders of the wrinkle presets at 85 on the sample head, bisect beside aligned.

    .venv/bin/python tools/render_closeups.py [--out DIR] [--regions forehead,crows_feet,glabellar]
        [--size 360x270] [--samples 16] [--lines clean|all] [--methods bisect,aligned]
        [--light 78] [--sheet NAME.png]

Opens ``sample_blends/hm08_head.blend`` (object "Head", 4280 vertices, metres, its stored hm08
landmarks), places each region's preset lines as ``age`` does (male, seed 0) and takes them at
85 years, where every preset of these regions is at full depth and old width (the wide shape
alone: the narrow key's weight ``s (1 - s) c`` is 0 at ``s = 1``). Each method plans and ages
the head through the core (:func:`headaging_addon.core.wrinkles.plan.plan_wrinkle_aging`, smooth
placement, the head's own vertex normals for the displacement), as Apply Aging does, and the
aged arrays become a smooth-shaded mesh whose normals Blender computes, as on an aged head. No
shape change or skin: a plain skin-coloured material, so only the crease's shading shows.

``--lines clean`` (default) keeps, per region, the lines the aligned cut takes together without
falling back to bisection (greedy, in preset order; overlapping bands still fall back, see issue
14), and bisects the same lines; ``all`` takes every line (aligned may then report bisection).

Each close-up looks along the head's forward axis at the region's lines, under a sun grazing
the skin at ``--light`` degrees from the view axis, coming from across the lines (from above for
the forehead's horizontal lines, from the side for the glabella's vertical ones), plus a faint
fill. Cycles on the CPU, direct light only (no bounce noise) and no denoising (it would blur the
shading defects), a few seconds per image. Writes ``<region>_<method>.png`` and a labelled sheet (rows: regions; columns: methods)
into ``--out`` and prints, per image, the lines used, vertices added and the method that ran.
Not part of the add-on.
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import time
import zlib
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import bpy  # noqa: E402

from mathutils import Vector  # noqa: E402

from headaging_addon.blender.io import mesh as meshio  # noqa: E402
from headaging_addon.blender.io import render  # noqa: E402
from headaging_addon.blender.services import age as age_service  # noqa: E402
from headaging_addon.blender.services import shape as shape_service  # noqa: E402
from headaging_addon.core.refine import plan as refine_plan  # noqa: E402
from headaging_addon.core.wrinkles import plan as wplan  # noqa: E402
from headaging_addon.core.wrinkles import presets as wp  # noqa: E402

SAMPLE = REPO / "sample_blends" / "hm08_head.blend"
REGIONS = ("forehead", "crows_feet", "glabellar")
METHODS = ("bisect", "aligned")
SIDED = ("crows_feet",)  # framed on one side
AGE = 85.0


def load_head():
    """The sample head: ``(object, V (n, 3), fv, fs, N (n, 3) Blender's normals, landmarks)``."""
    age_service.ensure_registered()
    meshio.load_file(str(SAMPLE))
    head = bpy.data.objects["Head"]
    V = meshio.get_positions(head.data)
    fv, fs = meshio.get_faces(head.data)
    N = meshio.get_normals(head.data)
    if not len(head.headaging_landmarks.items):
        shape_service.load_hm08_landmarks(head)  # as ``age`` does on an hm08 head
    return head, V, fv, fs, N, shape_service.get_landmarks(head)


def region_specs(V, N, landmarks, region):
    """The region's preset lines at 85 years: wrinkle spec dicts (full depth, the width at 85)."""
    wrinkles, skipped = wp.preset_wrinkles(V, N, landmarks, "male", presets=(region,))
    if skipped:
        raise SystemExit(f"preset {region} skipped: {skipped}")
    out = []
    for w in wrinkles:
        assert w.full_age <= AGE, f"{w.name} is not at full depth at {AGE:g}"
        out.append(w.wide_spec_dict() if w.grows else w.spec_dict())
    return out


def plan(V, fv, fs, specs, method):
    """``plan_wrinkle_aging`` of ``specs`` by ``method``; returns (aging, the method that ran)."""
    aging = wplan.plan_wrinkle_aging(V, fv, fs, specs, method=method)
    ran = {row.get("refine", method) for row in aging.wrinkles if row.get("enabled", True)}
    return aging, ran.pop() if len(ran) == 1 else ",".join(sorted(ran))


def clean_lines(V, fv, fs, specs):
    """The greedy subset of ``specs`` (in order) that the aligned cut takes without falling back."""
    keep = []
    for s in specs:
        if plan(V, fv, fs, keep + [s], "aligned")[1] == "aligned":
            keep.append(s)
    return keep


def aged_object(name, V, fv, fs, N, aging, material, displace=True):
    """A smooth-shaded mesh object of the head aged by ``aging`` (Blender computes its normals);
    ``displace=False``: refined only (the crease's refinement without its displacement)."""
    V2, fv2, fs2 = wplan.apply_aging(aging, V, fv, fs, normals=N)
    if not displace:
        V2 = refine_plan.apply_positions(aging.plan, V)
    me = meshio.arrays_to_mesh(name, V2, fv2, fs2)
    me.polygons.foreach_set("use_smooth", np.ones(len(me.polygons), dtype=bool))
    me.materials.append(material)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def skin_material():
    """A plain, slightly glossy skin colour: shading, not texture, shows the crease."""
    mat = bpy.data.materials.new("CloseupSkin")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.75, 0.55, 0.45, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.55
    return mat


def region_view(V, specs, frame, region, side="L"):
    """Target (3,), view direction (3,, toward the camera), framed width and the light's in-plane
    direction (3,) across the lines. Presets with sides (crow's feet) are framed on ``side`` only,
    from a camera turned 35 degrees toward it (the temple faces sideways)."""
    sided = [s for s in specs if s["name"].split()[1].startswith(side)] if region in SIDED else []
    shown = sided or specs
    pts = np.concatenate([V[s["vertices"]] for s in shown])
    target = (pts.min(axis=0) + pts.max(axis=0)) / 2
    view = frame.forward
    if sided:
        lateral = np.sign((target - V.mean(axis=0)) @ frame.right)
        view = math.cos(math.radians(35)) * frame.forward + math.sin(math.radians(35)) * lateral * frame.right
    along = np.zeros(3)
    for s in shown:
        d = V[s["vertices"][-1]] - V[s["vertices"][0]]
        along += d if d @ frame.right >= 0 else -d  # lines' mean direction, signs aligned
    along -= (along @ view) * view
    along /= np.linalg.norm(along)
    across = np.cross(view, along)
    if across @ frame.up < 0:
        across = -across
    side_axis = np.cross(frame.up, view)
    lat, up = pts @ side_axis, pts @ frame.up
    extent = max(lat.max() - lat.min(), 1.33 * (up.max() - up.min()), 0.03)
    return target, view, extent, across


class _Frame:
    """World-space forward, up and right of the head (the demo's :func:`render.face_frame`)."""

    def __init__(self, head):
        _, _, self.forward, self.up = render.face_frame(head)
        self.right = np.cross(self.up, self.forward)


def setup_closeup(scene, frame, view, target, extent, across, args):
    """Camera along ``view`` framing ``extent`` metres wide; grazing sun from ``across``; faint fill."""
    for ob in [o for o in scene.objects if o.type in {"LIGHT", "CAMERA"}]:
        bpy.data.objects.remove(ob)
    cam_data = bpy.data.cameras.new("Closeup")
    cam_data.lens = 85.0
    cam_data.clip_start = 0.002  # the caption sits just beyond it, in front of the skin
    cam = bpy.data.objects.new("Closeup", cam_data)
    scene.collection.objects.link(cam)
    dist = 1.2 * extent * cam_data.lens / cam_data.sensor_width
    cam.location = Vector(target + view * dist)
    cam.rotation_euler = render._look(-view, frame.up)
    scene.camera = cam
    a = math.radians(args.light)
    to_light = math.cos(a) * view + math.sin(a) * across
    sun_data = bpy.data.lights.new("Grazing", "SUN")
    sun_data.energy = 5.0
    sun_data.angle = math.radians(1.0)
    sun = bpy.data.objects.new("Grazing", sun_data)
    scene.collection.objects.link(sun)
    sun.rotation_euler = render._look(-to_light, frame.up if abs(across @ frame.up) < 0.9 else frame.right)
    fill_data = bpy.data.lights.new("Fill", "SUN")
    fill_data.energy = 0.4
    fill = bpy.data.objects.new("Fill", fill_data)
    scene.collection.objects.link(fill)
    fill.rotation_euler = render._look(-view, frame.up)
    if scene.world is None:
        scene.world = bpy.data.worlds.new("Closeup")
    scene.world.color = (0.01, 0.01, 0.012)
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y = args.size
    r.resolution_percentage = 100
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGB"
    r.image_settings.compression = 100
    r.dither_intensity = 0.0  # no dither noise: smaller PNGs, and the shading steps stay as they are
    scene.cycles.device = "CPU"
    scene.cycles.samples = args.samples
    scene.cycles.use_denoising = False
    scene.cycles.max_bounces = 0  # direct light only: no path-tracing noise on the shading looked at
    scene.view_settings.view_transform = "Standard"
    return cam


def render_region(head_data, frame, region, args, material):
    """Plan, age and render one region by each method; returns the PNG paths and caption labels."""
    head, V, fv, fs, N, landmarks = head_data
    scene = bpy.context.scene
    specs = region_specs(V, N, landmarks, region)
    if args.lines == "clean":
        specs = clean_lines(V, fv, fs, specs)
    # the world frame is the object frame here (the sample head has an identity matrix)
    target, view, extent, across = region_view(V, specs, frame, region)
    out = []
    for method in args.methods:
        t = time.perf_counter()
        aging, ran = plan(V, fv, fs, specs, method)
        ob = aged_object(f"{region}_{method}", V, fv, fs, N, aging, material, not args.undisplaced)
        for other in scene.objects:
            if other.type == "MESH":
                other.hide_render = other is not ob and other.name != "Eyes"
        cam = setup_closeup(scene, frame, view, target, extent, across, args)
        label = f"{region} {method}" + ("" if ran == method else f" (ran {ran})")
        render.caption(scene, cam, label).visible_shadow = False  # no text shadow on the skin
        path = render.render_png(scene, str(args.out / f"{region}_{method}.png"))
        added = sum(r["vertices_added"] for r in aging.wrinkles if r.get("enabled", True))
        print(
            f"{region} {method}: lines {[s['name'] for s in specs]}, ran {ran}, {added} vertices added, "
            f"{time.perf_counter() - t:.1f} s -> {path}"
        )
        out.append(path)
        bpy.data.objects.remove(ob)
    return out


def write_png_rgb(path, rgb):
    """Write (h, w, 3) uint8 pixels (row 0 at the top) as a PNG, each row filtered by its difference
    to the row above ("Up"), deflated at level 9: a small file for README."""
    h, w, _ = rgb.shape
    up = np.diff(rgb.astype(np.int16), axis=0, prepend=0).astype(np.uint8)  # modulo 256
    raw = np.concatenate([np.full((h, 1), 2, np.uint8), up.reshape(h, 3 * w)], axis=1).tobytes()

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 9))
    Path(path).write_bytes(data + chunk(b"IEND", b""))
    return path


def sheet(paths, out_path, columns, gap=4):
    """The renders ``paths`` in rows of ``columns`` on black, as an 8-bit RGB PNG."""
    images = [render.read_png(p)[..., :3] for p in paths]
    h, w = images[0].shape[:2]
    rows = (len(images) + columns - 1) // columns
    out = np.zeros((rows * h + (rows + 1) * gap, columns * w + (columns + 1) * gap, 3), np.float32)
    for i, img in enumerate(images):
        r, c = divmod(i, columns)
        out[gap + r * (h + gap) : gap + r * (h + gap) + h, gap + c * (w + gap) : gap + c * (w + gap) + w] = (
            img
        )
    return write_png_rgb(out_path, np.round(np.clip(out, 0.0, 1.0) * 255).astype(np.uint8))


def _size(text):
    w, h = (int(x) for x in text.lower().split("x"))
    return w, h


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "out" / "closeups")
    ap.add_argument("--regions", default=",".join(REGIONS))
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--size", type=_size, default=(360, 270), help="WxH pixels")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--lines", choices=("clean", "all"), default="clean")
    ap.add_argument("--light", type=float, default=78.0, help="sun angle from the view axis, degrees")
    ap.add_argument("--undisplaced", action="store_true", help="refine only, no crease (diagnosis)")
    ap.add_argument("--sheet", default="closeups.png", help="file name of the sheet in --out")
    args = ap.parse_args(argv)
    args.methods = args.methods.split(",")
    args.out.mkdir(parents=True, exist_ok=True)
    head_data = load_head()
    assert np.allclose(np.array(head_data[0].matrix_world), np.eye(4)), "expects an untransformed head"
    head_data[0].hide_render = True
    frame = _Frame(head_data[0])
    material = skin_material()
    paths = []
    for region in args.regions.split(","):
        if region not in wp.PRESETS:
            raise SystemExit(f"unknown preset {region!r}; known: {', '.join(wp.PRESETS)}")
        paths += render_region(head_data, frame, region, args, material)
    print(f"wrote {sheet(paths, args.out / args.sheet, len(args.methods))}")


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:])
