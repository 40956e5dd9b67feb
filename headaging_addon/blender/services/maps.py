"""Wrinkles as maps: bake a head's wrinkles into height, normal and mask images, and the
in-Blender *Wrinkles as Maps* mode that puts them into the head's material.

    from headaging_addon.blender.services import maps as maps_service
    report = maps_service.apply_maps(head, size=2048)   # images + nodes, strength driven by age
    maps_service.clear_maps(head)                       # exactly those nodes and images gone

The work is :func:`headaging_addon.core.maps.bake.bake_maps` (the geometry's erosion field
per texel, no refinement); this module feeds it the base mesh, its UVs and Blender's
MikkTSpace frames, and writes files or images.

The material mode adds, all named ``Headaging Maps ...``: a UV Map node, two Image Texture
nodes (height, normal; Non-Color), a Normal Map node (tangent space, linked to the Principled
BSDF's Normal; ``shading="BUMP"`` links a Bump node fed by the height instead) and, with
``displace=True``, a Displacement node (object space, midlevel 0) into the Material Output,
the material then set to displacement only so the shading is not bumped twice. Their strength
(Normal Map strength, Bump strength, Displacement scale) is driven by ``headaging_age.years``:
0 at the head's modelled age (``headaging_age.base_age``), 1 at 90. What was replaced (the BSDF
Normal link, the output's Displacement link, the displacement method) is stored as JSON in the
material's custom property ``headaging_maps`` and put back by :func:`clear_maps`.
"""

from __future__ import annotations

import json
import os
import time

import bpy

import numpy as np

from ...core import hm08
from ...core import landmarks as lm
from ...core.demographics import AGE_MAX
from ...core.errors import HeadagingError
from ...core.maps import encode, files
from ...core.maps.bake import bake_maps
from ...core.wrinkles import presets as wp
from ..io import maps as mapio
from ..io import mesh as meshio
from ..registration import ensure_registered  # noqa: F401 (part of the service API)

FORMATS = ("exr", "png16")
PREFIX = "Headaging Maps"
PROP = "headaging_maps"


# ----------------------------------------------------------------------------- baking


def base_mesh(obj):
    """The mesh to bake on: the pre-aging original when the object carries refined aging."""
    from . import wrinkles as ws

    if obj is None or obj.type != "MESH":
        raise HeadagingError(f"{getattr(obj, 'name', 'nothing')!s} is not a mesh object")
    original = obj.headaging_wrinkles.original_mesh if ws.is_aged(obj) else None
    return original if original is not None else obj.data


def specs_from_entries(entries):
    """Core wrinkle settings from parsed spec entries (``wrinkles.parse_spec``); groups are
    ignored: the maps combine every wrinkle by the largest displacement."""
    out = []
    for e in entries:
        d = {k: e[k] for k in ("name", "depth", "width", "taper", "enabled")}
        if "vertices" in e:
            d["vertices"] = list(e["vertices"])
        else:
            d["points"] = np.asarray(e["points"], dtype=np.float64).tolist()
        out.append(d)
    return out


def one_width_per_line(obj, specs):
    """``specs`` (dicts of ``obj``'s list entries) without the old-width twins *Age Head* adds (an
    entry whose ``old_width_of`` names another entry: the same line at its old width). The maps
    combine wrinkles by the largest displacement, so both widths of one line at full depth would
    give a narrow groove with wide shoulders; the maps keep the young width, as ``bake --years``
    does."""
    from . import wrinkles as ws

    names = {s["name"] for s in specs}
    twins = ws.old_width_twins(obj)
    return [s for s in specs if twins.get(s["name"]) not in names]


def head_landmarks(obj, mesh, landmarks=None):
    """Landmarks ``{name: vertex}`` for the presets: given, else stored on ``obj``, else the hm08
    defaults when the mesh has the MakeHuman hm08 topology (nothing is stored on the object)."""
    from . import shape as ss

    n = len(mesh.vertices)
    if landmarks is not None:
        lm.check_names(landmarks)
        lm.check_indices(landmarks, n)
        return dict(landmarks), "given"
    if len(obj.headaging_landmarks.items):
        return ss.get_landmarks(obj), "stored on the object"
    fv, fs = meshio.get_faces(mesh)
    match = hm08.match_hm08(fv, fs, n)
    if match is not None:
        defaults = {k: int(match.head_vertices[i]) for k, i in lm.load_hm08_defaults().items()}
        return defaults, "hm08 defaults (the mesh has the MakeHuman hm08 topology)"
    raise HeadagingError(f"{obj.name!r} has no landmarks: pass --landmarks L.json")


def preset_specs(obj, sex, *, landmarks=None, seed=0, years=None):
    """The region presets of the age control at full depth: ``(specs, regions, info)``.

    ``regions`` maps each wrinkle to its preset; ``info`` per preset: its wrinkles, onset and
    full-depth ages and, with ``years``, the fraction of full depth the age control gives it then.
    """
    from . import shape as ss

    mesh = base_mesh(obj)
    marks, source = head_landmarks(obj, mesh, landmarks)
    V = meshio.get_positions(mesh)
    N = meshio.get_normals(mesh)
    found, skipped = wp.preset_wrinkles(V, N, marks, sex, metres_per_unit=ss.metres_per_unit(obj), seed=seed)
    if not found:
        raise HeadagingError(f"no wrinkle preset could be placed on {obj.name!r} (landmarks missing)")
    specs = [w.spec_dict() for w in found]
    regions = {w.name: w.preset for w in found}
    info = {}
    for w in found:
        r = info.setdefault(w.preset, {"wrinkles": [], "onset_age": w.onset_age, "full_age": w.full_age})
        r["wrinkles"].append(w.name)
        r["onset_age"] = min(r["onset_age"], w.onset_age)
    for r in info.values():
        r["onset_age"] = round(r["onset_age"], 2)
        if years is not None:
            r["weight"] = round(wp.depth_fraction(years, r["onset_age"], r["full_age"]), 4)
    skipped = {k: f"missing landmarks: {', '.join(v)}" for k, v in skipped.items()}
    return specs, regions, {"regions": info, "landmarks": source, "presets_skipped": skipped}


def bake_object(obj, specs, *, regions=None, size=2048, margin=16, uv=None, directx=False, progress=None):
    """Bake ``specs`` on ``obj``'s base mesh in its UV map ``uv`` (default: the render one).

    Returns ``(BakedMaps, uv map name)``."""
    mesh = base_mesh(obj)
    uv_name = mapio.uv_map_name(mesh, uv)
    corner_uv, tangents, signs, normals = mapio.corner_frames(mesh, uv_name)
    V = meshio.get_positions(mesh)
    fv, fs = meshio.get_faces(mesh)
    maps = bake_maps(
        V,
        fv,
        fs,
        corner_uv,
        specs,
        size=size,
        margin=margin,
        tangents=tangents,
        signs=signs,
        corner_normals=normals,
        regions=regions,
        directx=directx,
        progress=progress,
    )
    return maps, uv_name


def map_files(maps, outdir, fmt="exr", stem=""):
    """``(files {path: bytes}, report)`` for the maps: ``height``, ``normal`` and one
    ``mask_<region>`` per region in ``outdir``. Several UDIM tiles give ``NAME.1001.ext``, ...,
    and the report names them ``NAME.<UDIM>.ext``. With ``png16`` the height is stored as
    ``height = code / 65535 * scale + offset`` (``report["encoding"]``)."""
    if fmt not in FORMATS:
        raise HeadagingError(f"unknown map format {fmt!r}; choose one of {', '.join(FORMATS)}")
    ext = ".exr" if fmt == "exr" else ".png"
    udim = list(maps.tiles) != [1001]
    enc = encode.height_encoding(*maps.height_range)
    out = {}

    def name(kind, tile=None):
        base = f"{stem}{kind}"
        if not udim:
            return os.path.join(outdir, base + ext)
        return os.path.join(outdir, f"{base}.{'<UDIM>' if tile is None else tile}{ext}")

    def put(kind, array, tile):
        if fmt == "exr":
            out[name(kind, tile)] = files.exr_bytes(array)
        else:
            out[name(kind, tile)] = files.png16_bytes(array)

    for tile, tm in maps.tiles.items():
        put("height", tm.height if fmt == "exr" else encode.quantise(tm.height, enc), tile)
        put("normal", tm.normal, tile)
        for region in maps.regions:
            if region:
                put(f"mask_{region}", maps.mask(tile, region), tile)
    report = {
        "height": name("height"),
        "normal": name("normal"),
        "masks": {r: name(f"mask_{r}") for r in maps.regions if r},
    }
    extra = {"tiles": list(maps.tiles), "format": fmt}
    if fmt == "png16":
        extra["encoding"] = {"height": dict(enc, formula="height = png / 65535 * scale + offset")}
    return out, report, extra


# ----------------------------------------------------------------------------- material mode


def has_maps(obj):
    """True when ``obj``'s material carries the maps this module added."""
    mat = maps_material(obj)
    return mat is not None and PROP in mat


def maps_material(obj):
    """The material that holds ``obj``'s wrinkle maps, or None."""
    name = obj.get(PROP) if obj is not None else None
    return bpy.data.materials.get(name) if isinstance(name, str) else None


def _check_object(obj):
    from . import wrinkles as ws

    if obj is None or obj.type != "MESH":
        raise HeadagingError(f"{getattr(obj, 'name', 'nothing')!s} is not a mesh object")
    if obj.mode != "OBJECT":
        raise HeadagingError(
            f"{obj.name} is in {obj.mode.replace('_', ' ').title()} Mode; switch to Object Mode"
        )
    if ws.is_aged(obj):
        raise HeadagingError(
            f"{obj.name} carries Apply Aging geometry: Clear Aging first (the maps replace the refinement)"
        )
    mat = obj.active_material
    if mat is not None and mat.library is not None:
        raise HeadagingError(
            f"{obj.name}: its material {mat.name!r} is linked from a library; make it local first"
        )
    return mat


def _folder_and_pack(pack):
    saved = bool(bpy.data.filepath)
    if pack is None:
        pack = not saved
    if not pack and not saved:
        raise HeadagingError("save the .blend first to keep the maps beside it, or pack them into the file")
    return pack


def apply_maps(
    obj, *, size=2048, margin=16, shading="NORMAL_MAP", displace=False, pack=None, uv=None, progress=None
):
    """*Wrinkles as Maps*: bake ``obj``'s enabled wrinkles (no refinement) and feed the images to
    its material through nodes whose strength the age drives (see the module notes).

    ``pack``: pack the images into the .blend (default when the file is unsaved) or keep them as
    EXR files beside it. Returns a report dict. Validates before it changes anything.
    """
    import shutil
    import tempfile

    from . import wrinkles as ws

    started = time.perf_counter()
    if shading not in ("NORMAL_MAP", "BUMP"):
        raise HeadagingError(f"shading must be NORMAL_MAP or BUMP, got {shading!r}")
    mat = _check_object(obj)
    pack = _folder_and_pack(pack)
    if mat is not None and mat.node_tree is not None:
        if _principled(mat) is None:
            raise HeadagingError(f"material {mat.name!r} has no Principled BSDF to take the wrinkle normals")
        if _output(mat) is None:
            raise HeadagingError(f"material {mat.name!r} has no active Material Output")
    specs = one_width_per_line(
        obj, [s.to_dict() for s in ws.wrinkle_specs(obj, meshio.get_positions(base_mesh(obj)))]
    )
    maps, uv_name = bake_object(obj, specs, size=size, margin=margin, uv=uv, progress=progress)
    if has_maps(obj):
        clear_maps(obj)
        mat = obj.active_material
    stem = bpy.path.clean_name(obj.name) + "_wrinkles_"
    folder = tempfile.mkdtemp(prefix="headaging_maps_") if pack else bpy.path.abspath("//")
    try:
        data, named, _ = map_files(maps, folder, "exr", stem=stem)
        mapio.write_files(data)
        images = {k: mapio.load_image(named[k], f"{stem}{k}", pack) for k in ("height", "normal")}
        if not pack:
            for img in images.values():
                img.filepath = bpy.path.relpath(img.filepath)
    finally:
        if pack:
            shutil.rmtree(folder, ignore_errors=True)
    record = _build_nodes(obj, mat, images, uv_name, shading, displace)
    report = {
        "object": obj.name,
        "material": record["material"],
        "images": record["images"],
        "nodes": record["nodes"],
        "packed": pack,
        "tiles": list(maps.tiles),
        "size": size,
        "wrinkles": maps.wrinkles,
        "seconds": round(time.perf_counter() - started, 3),
    }
    return report


def _principled(mat):
    return next((n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)


def _output(mat):
    return next((n for n in mat.node_tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)


def _link_source(socket):
    link = socket.links[0] if socket.is_linked else None
    return [link.from_node.name, link.from_socket.identifier] if link else None


def _build_nodes(obj, mat, images, uv_name, shading, displace):
    from . import age as age_service

    record = {"nodes": [], "images": [im.name for im in images.values()], "created_material": mat is None}
    if mat is None:
        mat = bpy.data.materials.new(f"{obj.name} Skin")
        obj.data.materials.append(mat)
        obj.active_material_index = len(obj.data.materials) - 1
    if bpy.app.version < (5, 0, 0) and not mat.use_nodes:
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = _principled(mat)
    out = _output(mat)
    if bsdf is None or out is None:
        raise HeadagingError(f"material {mat.name!r} needs a Principled BSDF and a Material Output")
    record["material"] = mat.name
    record["normal_link"] = _link_source(bsdf.inputs["Normal"])
    x, y = bsdf.location.x - 900, bsdf.location.y - 500

    def add(kind, label, dx, dy):
        node = nodes.new(kind)
        node.name = node.label = f"{PREFIX} {label}"
        node.location = (x + dx, y + dy)
        record["nodes"].append(node.name)
        return node

    uvn = add("ShaderNodeUVMap", "UV", 0, 0)
    uvn.uv_map = uv_name
    tex = {}
    for i, kind in enumerate(("height", "normal")):
        tex[kind] = add("ShaderNodeTexImage", kind.title(), 250, -300 * i)
        tex[kind].image = images[kind]
        tex[kind].interpolation = "Cubic" if kind == "height" else "Linear"
        links.new(uvn.outputs["UV"], tex[kind].inputs["Vector"])
    driven = []
    if shading == "NORMAL_MAP":
        nm = add("ShaderNodeNormalMap", "Normal Map", 550, -300)
        nm.space, nm.uv_map = "TANGENT", uv_name
        links.new(tex["normal"].outputs["Color"], nm.inputs["Color"])
        links.new(nm.outputs["Normal"], bsdf.inputs["Normal"])
        driven.append(nm.inputs["Strength"])
    else:
        bump = add("ShaderNodeBump", "Bump", 550, 0)
        bump.inputs["Distance"].default_value = 1.0
        links.new(tex["height"].outputs["Color"], bump.inputs["Height"])
        links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
        driven.append(bump.inputs["Strength"])
    record["displacement_link"] = _link_source(out.inputs["Displacement"])
    record["displacement_method"] = None
    if displace:
        disp = add("ShaderNodeDisplacement", "Displacement", 550, 300)
        disp.space = "OBJECT"
        disp.inputs["Midlevel"].default_value = 0.0
        links.new(tex["height"].outputs["Color"], disp.inputs["Height"])
        links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
        record["displacement_method"] = mat.displacement_method
        mat.displacement_method = "DISPLACEMENT"  # bump from the displacement too would shade it twice
        driven.append(disp.inputs["Scale"])
    onset = float(obj.headaging_age.base_age)
    record["drivers"] = [[s.node.name, s.identifier] for s in driven]
    for socket in driven:
        age_service.add_age_driver(socket, "default_value", obj, onset, AGE_MAX)
    mat[PROP] = json.dumps(record)
    obj[PROP] = mat.name
    return record


def clear_maps(obj):
    """Remove exactly what :func:`apply_maps` added (nodes, their drivers, images; the material too
    when it made one) and put back the links and the displacement method it replaced."""
    mat = maps_material(obj)
    if mat is None or PROP not in mat:
        raise HeadagingError(f"{getattr(obj, 'name', 'nothing')!s} has no wrinkle maps: nothing to clear")
    record = json.loads(mat[PROP])
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    for name, identifier in record.get("drivers", []):
        node = nodes.get(name)
        socket = next((s for s in node.inputs if s.identifier == identifier), None) if node else None
        if socket is not None:
            socket.driver_remove("default_value")
    for name in record["nodes"]:
        node = nodes.get(name)
        if node is not None:
            nodes.remove(node)
    bsdf, out = _principled(mat), _output(mat)
    for target, key in (
        (bsdf.inputs["Normal"] if bsdf else None, "normal_link"),
        (out.inputs["Displacement"] if out else None, "displacement_link"),
    ):
        source = record.get(key)
        node = nodes.get(source[0]) if source else None
        socket = next((s for s in node.outputs if s.identifier == source[1]), None) if node else None
        if target is not None and socket is not None:
            links.new(socket, target)
    if record.get("displacement_method"):
        mat.displacement_method = record["displacement_method"]
    for name in record["images"]:
        img = bpy.data.images.get(name)
        if img is not None:
            bpy.data.images.remove(img)
    del mat[PROP]
    del obj[PROP]
    if record.get("created_material"):
        slot = obj.data.materials.find(mat.name)
        if slot >= 0:
            obj.data.materials.pop(index=slot)
        bpy.data.materials.remove(mat)
