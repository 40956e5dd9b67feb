"""Wrinkle services: what the operators, the command line and user scripts call.

A plain import path for scripts::

    from headaging_addon.blender.services import wrinkles as ws
    ws.add_wrinkle(obj, [[x, y, z], ...], depth=0.0004, width=0.003, taper=0.006)
    report = ws.apply_aging(obj)
    ws.transfer_aging(obj, [other_head, ...])
    ws.clear_aging(obj)

Every function validates everything first and raises
:class:`~headaging_addon.core.errors.HeadagingError` (message names the problem) before it
changes anything; the work itself is in ``core`` (paths, bands, refinement plan, erosion).

What *Apply Aging* leaves on an object (see ``blender.properties.wrinkles`` for the stored data):

- the mesh refined by the core's plan (base vertices keep their indices, new ones appended),
  written from arrays with its UV maps, colours, other attributes, vertex groups, materials,
  seams and sharp edges carried to the new elements (:mod:`..io.refinement` lists what is kept);
- the object's own shape keys kept (MPFB2's live macro keys, anything the user made), each
  refined with the mesh: a new vertex follows every key as its source vertices do;
- shape keys ``Basis`` (the refined, undisplaced mesh; the mesh's own reference key when it has
  keys) and one key per wrinkle group, relative to it,
  ``Wrinkles`` for the wrinkles without a group and ``Wrinkles: <group>`` for the others
  (:func:`group_key_name`), value 1 = full depth: every vertex moved by its group's erosion
  along ``core.wrinkles.displacement_normals`` (the unrefined mesh's area-weighted vertex
  normals, :func:`headaging_addon.core.mesh.vertex_normals`: the core run's
  ``SurfaceMesh.normals`` on an apply, computed again on a replay, the same bits; interpolated
  to the new vertices by the plan). Wrinkles combine by the core's rule within a group; group keys simply add;
- a FLOAT POINT attribute ``headaging_erosion``: the displacement length per vertex of all
  enabled wrinkles together, in object units;
- the aging record (``WrinkleAging.to_dict()`` plus ``"groups"``: each group's key name, wrinkle
  names and sparse erosion; stored compactly, :func:`encode_record`) and an untouched copy of the
  pre-aging mesh (a mesh datablock ``<mesh>.headaging_original`` that the object points to), so
  re-applying starts from the original and *Clear Aging* gives it back vertex for vertex.

Edits made to the aged mesh itself (sculpting, shape keys added later) are discarded by a
re-apply or a Clear: both start from the stored original (a re-apply copies its geometry back
into the aged mesh datablock, which keeps its name, materials and properties; a Clear gives the
object the stored datablock itself). Objects with a Multires modifier are refused.
"""

from __future__ import annotations

import time

import bpy

import numpy as np

from ...core import mesh as cmesh
from ...core.errors import HeadagingError, TopologyMismatch
from ...core.wrinkles.record import (  # noqa: F401 (part of the service API)
    check_erosion,
    decode_record,
    encode_record,
    group_entries,
    group_erosions,
    packed_aging_record,
    record_groups,
    sparse_erosion,
)
from ...core.wrinkles.spec import check_controls, parse_spec, spec_from_controls  # noqa: F401 (service API)
from ..io import mesh as meshio
from ..io import refinement as refine_apply
from ..io import shape_keys
from ..registration import ensure_registered  # noqa: F401 (part of the service API)
from .wrinkle_list import (  # noqa: F401 (the wrinkle list: part of the service API)
    add_wrinkle,
    add_wrinkle_from_selection,
    check_on_skin,
    default_lengths,
    head_shape,
    move_wrinkle,
    old_width_twins,
    remove_wrinkle,
    selected_vertices_in_order,
    set_wrinkles_from_spec,
    skin_prefix,
    wrinkle_specs,
)
from .wrinkle_state import (  # noqa: F401 (BASIS_KEY ... is_wrinkle_key: part of the service API)
    BASIS_KEY,
    EROSION_ATTR,
    SHAPE_KEY,
    check_editable,
    check_faces,
    check_mesh_object,
    check_modifiers,
    group_key_name,
    is_aged,
    is_headaging_key,
    is_wrinkle_key,
    make_backup,
    restore,
    source_mesh,
)

# ----------------------------------------------------------------------------- writing


def _group_erosions(obj, aging):
    """Erosion of each wrinkle group on the shared plan: ``[(group, key, names, erosion)]``."""
    members = [(w.name, w.group) for w in obj.headaging_wrinkles.items if w.enabled]
    return group_erosions(aging, members, group_key_name)


def _write_aging(
    obj, src, aging, groups, record_text, source, timings, base_normals=None, base=None, keys=None
):
    """Refine ``obj.data`` from ``src`` by ``aging.plan``; write the group shape keys, attribute and record.

    groups: ``[(shape key name, erosion (n+p,))]``. base_normals: (n, 3) area-weighted unit vertex
    normals of the shape the wrinkles are drawn on (the core's ``SurfaceMesh.normals``), else
    computed here from ``src``; base: ``(V_basis, face_verts, face_starts)`` of ``src`` when
    already read; keys: the shape keys to carry (see :func:`head_shape`): each block's new
    vertices follow the plan's weights of its base positions, so every key keeps deforming them.
    """
    from ...core.refine import plan as refine
    from ...core.wrinkles.plan import displaced_groups

    wl = obj.headaging_wrinkles
    first = not is_aged(obj)
    n_before = len(src.vertices)
    backup = make_backup(obj) if first else wl.original_mesh
    try:
        t = time.perf_counter()
        if base_normals is None:
            V_base = meshio.get_positions(src)
            fv_base, fs_base = meshio.get_faces(src)
            base_normals = cmesh.vertex_normals(V_base, fv_base, fs_base)
        shape_keys.remove(obj)
        if src is not obj.data:  # re-apply: the original geometry back first (bmesh copies every layer)
            restore(obj, src)
        V2, fv2, fs2 = refine_apply.apply_plan(aging.plan, obj, base=base)
        timings["refine_mesh"] = time.perf_counter() - t
        t = time.perf_counter()
        erosion = np.asarray(aging.erosion, dtype=np.float64)
        if erosion.shape != (len(V2),) or any(e.shape != (len(V2),) for _, e in groups):
            raise RuntimeError(f"erosion has shape {erosion.shape} for a refined mesh of {len(V2)} vertices")
        shapes, max_displacement = displaced_groups(aging.plan, base_normals, V2, groups)
        timings["normals_displace"] = time.perf_counter() - t
        t = time.perf_counter()
        mesh = obj.data
        if keys is None:
            obj.shape_key_add(name=BASIS_KEY, from_mix=False)
        else:
            shape_keys.restore(obj, keys, positions=lambda co: refine.apply_positions(aging.plan, co))
        first_wrinkle = len(mesh.shape_keys.key_blocks)
        for name, displaced in shapes:
            key = obj.shape_key_add(name=name, from_mix=False)
            points = getattr(key, "points", key.data)  # ShapeKey.points: a bulk array, 50-100x faster
            points.foreach_set("co", np.ascontiguousarray(displaced, dtype=np.float32).reshape(-1))
            key.value = 1.0
        obj.active_shape_key_index = first_wrinkle
        attr = mesh.attributes.get(EROSION_ATTR) or mesh.attributes.new(EROSION_ATTR, "FLOAT", "POINT")
        attr.data.foreach_set("value", erosion.astype(np.float32))
        mesh.update()
        wl.record = record_text
        wl.source = source
        wl.original_mesh = backup
        timings["shape_key_record"] = time.perf_counter() - t
    except Exception:
        # only a bug gets here (everything was validated before): leave the object unaged and consistent
        restore(obj, backup)
        shape_keys.remove(obj)
        shape_keys.restore(obj, keys)
        wl.record, wl.source, wl.original_mesh = "", "", None
        bpy.data.meshes.remove(backup)
        raise
    return {
        "object": obj.name,
        "vertices_before": n_before,
        "vertices_after": len(V2),
        "vertices_added": len(V2) - n_before,
        "faces_after": len(fs2) - 1,
        "shape_keys": [name for name, _ in shapes],
        "max_displacement": max_displacement,
        "warnings": [],
    }


def _progress_mapper(progress, lo, hi):
    if progress is None:
        return None
    return lambda fraction, message="": progress(lo + (hi - lo) * float(fraction), message)


# ----------------------------------------------------------------------------- services


def _remesh_locks(mesh, n_faces, fv, fs):
    """What the curvature remesh of the first ``n_faces`` faces must keep: ``(locked edges (l, 2),
    face groups (n_faces,))``: UV seams found in every UV map, edges marked seam or sharp, and the
    material of each face (edges between materials stay)."""
    from ...core.refine.remesh import corner_seams

    n_edges, k = len(mesh.edges), int(fs[n_faces])
    E = np.empty(2 * n_edges, dtype=np.int32)
    mesh.edges.foreach_get("vertices", E)
    E = E.reshape(-1, 2).astype(np.int64)
    locked = [np.zeros((0, 2), np.int64)]
    for name in ("uv_seam", "sharp_edge"):
        attr = mesh.attributes.get(name)
        if attr is not None and attr.domain == "EDGE":
            flag = np.zeros(n_edges, dtype=bool)
            attr.data.foreach_get("value", flag)
            locked.append(E[flag])
    for uv in mesh.uv_layers:
        buf = np.empty(2 * len(mesh.loops), dtype=np.float32)
        uv.uv.foreach_get("vector", buf)
        locked.append(corner_seams(fv[:k], fs[: n_faces + 1], buf.reshape(-1, 2)[:k]))
    groups = np.zeros(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("material_index", groups)
    return np.concatenate(locked), groups[:n_faces]


def _plan(remesh, on, specs, surface, src, progress, method):
    """The core's aging plan of ``specs`` on the mesh ``on`` = (V, fv, fs), remeshed first when asked,
    refined by ``method`` ("aligned" or "bisect")."""
    from ...core.wrinkles.plan import plan_wrinkle_aging
    from ...core.wrinkles.remeshed import METHODS, plan_remeshed_aging

    remesh = (remesh or "none").lower()
    if remesh not in METHODS:
        raise HeadagingError(f"remesh must be one of {', '.join(METHODS)}, got {remesh!r}")
    if remesh == "none":
        return plan_wrinkle_aging(*on, specs, surface=surface, progress=progress, method=method)
    locked, groups = _remesh_locks(src, len(on[2]) - 1, on[1], on[2])
    return plan_remeshed_aging(
        *on, specs, surface=surface, locked_edges=locked, face_groups=groups, progress=progress, method=method
    )


def refine_method(obj, refine=None):
    """The refinement method to run, lower case: ``refine`` when given, else the object's
    ``headaging_wrinkles.refine``; refused with :class:`HeadagingError` unless one of the core's methods."""
    from ...core.wrinkles.plan import METHODS

    method = (refine or obj.headaging_wrinkles.refine).lower()
    if method not in METHODS:
        raise HeadagingError(f"refine must be one of {', '.join(METHODS)}, got {method!r}")
    return method


def apply_aging(obj, progress=None, remesh=None, refine=None):
    """Age ``obj`` by its enabled wrinkles (re-applying first starts again from the stored original).

    progress: optional ``callback(fraction in [0, 1], message)``. remesh: "none" or "curvature"
    (re-triangulate the wrinkles' region along the principal curvature directions first,
    :mod:`headaging_addon.core.wrinkles.remeshed`); default: the object's ``headaging_wrinkles.remesh``.
    refine: "aligned" (cut the faces along the wrinkle's rows) or "bisect" (longest-edge bisection),
    see :func:`headaging_addon.core.wrinkles.plan.plan_wrinkle_aging`; default: the object's
    ``headaging_wrinkles.refine``.
    Returns a report dict: per wrinkle (``aging.wrinkles`` of the core), vertex counts,
    ``max_displacement`` (object units), ``timings`` (seconds: ``core``, ``blender`` and stages),
    ``remesh`` (the method and, when remeshed, its counts), ``refine`` (``{"method": ...}``, the
    refinement that ran, plus ``"requested"`` when the aligned cut was refused and bisection ran;
    the warnings say why) and ``warnings`` (one-line, non-fatal
    findings; always present, often empty).
    """
    from ...core.surface import prepare_surface
    from ...core.wrinkles import embed

    started = time.perf_counter()
    remesh = (remesh or obj.headaging_wrinkles.remesh).lower()
    method = refine_method(obj, refine)
    check_editable(obj)
    check_modifiers(obj)
    src = source_mesh(obj)
    keys, V, V_shape = head_shape(obj, src)
    fv, fs = meshio.get_faces(src)
    check_faces(obj, fs)
    specs = wrinkle_specs(obj, V, V_shape)
    skin = skin_prefix(fv, fs, len(V))
    if skin is not None:
        check_on_skin(obj, specs, skin)
    timings = {"read_mesh": time.perf_counter() - started}

    t = time.perf_counter()
    on = (V_shape, fv, fs) if skin is None else embed.skin_submesh(V_shape, fv, fs, *skin)
    surface = prepare_surface(*on)
    aging = _plan(remesh, on, specs, surface, src, _progress_mapper(progress, 0.0, 0.8), method)
    normals = surface.normals
    if skin is not None:  # planned on the skin alone: helpers are never snapped to, refined or moved
        aging = embed.embed_aging(aging, len(V), fv, fs)
        normals = cmesh.vertex_normals(V_shape, fv, fs)
    groups = _group_erosions(obj, aging)
    timings["core"] = time.perf_counter() - t
    t = time.perf_counter()
    record = packed_aging_record(aging)
    record["groups"] = group_entries(groups)
    text = encode_record(record)
    timings["record_json"] = time.perf_counter() - t
    if progress:
        progress(0.8, "writing the mesh")

    report = _write_aging(
        obj,
        src,
        aging,
        [(key, e) for _, key, _, e in groups],
        text,
        "",
        timings,
        base_normals=normals,
        base=(V, fv, fs),
        keys=keys,
    )
    if progress:
        progress(1.0, "done")
    timings["total"] = time.perf_counter() - started
    timings["blender"] = timings["total"] - timings["core"]
    report.update(wrinkles=list(aging.wrinkles), timings=timings)
    report["remesh"] = dict(aging.plan.stats.get("first", {}).get("remesh", {}), method=remesh)
    ran = next((row["refine"] for row in aging.wrinkles if "refine" in row), method)
    report["refine"] = {"method": ran} if ran == method else {"method": ran, "requested": method}
    report["warnings"] += _aging_warnings(aging.wrinkles)
    return report


def _aging_warnings(wrinkles):
    """One-line notes on the per-wrinkle rows of a core run that are worth a look but not an error."""
    out = []
    for row in wrinkles:
        if row.get("enabled", True) and row.get("max_displacement", 1.0) == 0.0:
            out.append(f"wrinkle {row['name']!r} moves no vertex (depth 0?)")
    notes = {row["refine_note"] for row in wrinkles if row.get("refine_note")}
    return out + sorted(notes)


def clear_aging(obj):
    """Give ``obj`` back the exact mesh it had before aging (positions, faces, UVs, attributes).

    The object gets the stored copy itself (renamed to the mesh's name); the aged mesh datablock is deleted.
    """
    check_editable(obj)
    if not is_aged(obj):
        raise HeadagingError(f"{obj.name} is not aged: nothing to clear")
    wl = obj.headaging_wrinkles
    original = source_mesh(obj)
    # swap datablocks rather than copy geometry back: the copy made before aging is the
    # original down to its internal layers; it takes over the aged mesh's name
    aged = obj.data
    name = aged.name
    wl.record = ""
    wl.source = ""
    wl.original_mesh = None
    obj.data = original
    bpy.data.meshes.remove(aged)
    original.name = name


def aging_record(obj):
    """The aging record (dict) stored on ``obj``, or ``None`` when it is not aged."""
    if not is_aged(obj):
        return None
    return decode_record(obj.headaging_wrinkles.record, n_verts=len(source_mesh(obj).vertices))


def load_aging(record, n_verts=None):
    """A core ``WrinkleAging`` from a record dict (or its JSON text); with ``n_verts`` (the vertex
    count of the mesh it belongs to) its packed arrays are inflated within the size limit
    (``core.wrinkles.record.record_byte_limit``)."""
    from ...core.wrinkles.plan import WrinkleAging

    if isinstance(record, str) or n_verts is not None:
        record = decode_record(record, arrays=True, n_verts=n_verts)
    return WrinkleAging.from_dict(record)


def replay_aging(record, targets, *, source="", progress=None):
    """Replay an aging ``record`` (dict, as :func:`aging_record` gives) on ``targets`` of its base topology.

    record may also be a core ``WrinkleAging`` or the record text stored on an aged object
    (``obj.headaging_wrinkles.record``: copied to the targets as it is, no re-encoding).
    Every target is checked first (editable, no Multires, same topology as the plan's base;
    its own shape keys are kept); if any fails, nothing changes and the error names each problem. Each target
    is refined by the same plan and displaced by the same erosion along its **own** normals.
    Returns one report dict per target (each with its ``warnings`` list, as :func:`apply_aging`).
    """
    from ...core.refine import plan as refine

    targets = list(targets)
    if not targets:
        raise HeadagingError("no target heads: select the derived heads, then the aged base last (active)")
    counts = {
        len(source_mesh(t).vertices) for t in targets if isinstance(t, bpy.types.Object) and t.type == "MESH"
    }
    text = None
    if isinstance(record, str):  # inflated within the limit of the targets' size, before anything else
        text, record = record, decode_record(record, arrays=True, n_verts=max(counts, default=0))
    elif not isinstance(record, dict):  # a core WrinkleAging
        record = record.to_dict()
    aging = load_aging(record)
    groups = record_groups(record, aging, SHAPE_KEY)
    problems, sources, mismatch = [], [], False
    for target in targets:
        try:
            check_editable(target)
            check_modifiers(target)
            src = source_mesh(target)
            fv, fs = meshio.get_faces(src)
            refine.check_topology(aging.plan, len(src.vertices), fv, fs)
            V_src = meshio.get_positions(src)
            check_erosion(aging.erosion, V_src, "the aging record")
            for key, e in groups:
                check_erosion(e, V_src, f"the aging record (shape key {key!r})")
            sources.append(src)
        except HeadagingError as exc:
            mismatch = mismatch or isinstance(exc, TopologyMismatch)
            problems.append(f"{getattr(target, 'name', target)}: {exc}")
    if problems:
        cls = TopologyMismatch if mismatch else HeadagingError
        raise cls("; ".join(problems) + " (nothing was changed)")
    text = text or encode_record(record)
    reports = []
    for i, (target, src) in enumerate(zip(targets, sources)):
        if progress:
            progress(i / len(targets), f"aging {target.name}")
        timings = {}
        t = time.perf_counter()
        aged_before = is_aged(target)
        keys, V_basis, V_shape = head_shape(target, src)
        fv, fs = meshio.get_faces(src)
        normals = cmesh.vertex_normals(V_shape, fv, fs)  # each head's own normals, of its own shape
        report = _write_aging(
            target, src, aging, groups, text, source, timings, normals, (V_basis, fv, fs), keys
        )
        if aged_before:
            report["warnings"].append(f"{target.name} was aged already: its earlier aging was replaced")
        timings["total"] = time.perf_counter() - t
        report["timings"] = timings
        reports.append(report)
    if progress:
        progress(1.0, "done")
    return reports


def transfer_aging(base_obj, targets, progress=None):
    """Transfer the aging of ``base_obj`` to the mesh objects ``targets`` (see :func:`replay_aging`)."""
    check_mesh_object(base_obj)
    if not is_aged(base_obj):
        raise HeadagingError(f"{base_obj.name} is not aged: Apply Aging on it first")
    kept = [t for t in targets if t is not base_obj]
    reports = replay_aging(base_obj.headaging_wrinkles.record, kept, source=base_obj.name, progress=progress)
    if len(kept) < len(targets):
        reports[0]["warnings"].append(f"{base_obj.name} is the source of the aging: left out of the targets")
    return reports
