"""The wrinkle list of an object (what Add Wrinkle, the list buttons and spec files edit) and
the shape the wrinkles are drawn on: the object's shape keys mixed, and the skin of a MakeHuman
mesh with helpers. Imported by :mod:`.wrinkles`, which the operators and commands call."""

from __future__ import annotations

import bpy

import bmesh
import numpy as np

from ...core import hm08
from ...core.errors import HeadagingError
from ...core.wrinkles.spec import check_controls, spec_from_controls
from ..io import mesh as meshio
from ..io import shape_keys
from ..properties.wrinkles import DEFAULT_DEPTH_M, DEFAULT_TAPER_M, DEFAULT_WIDTH_M
from .wrinkle_state import BASIS_KEY, check_mesh_object, is_headaging_key, is_wrinkle_key, source_mesh

# ----------------------------------------------------------------------------- wrinkle list


def default_lengths(scene=None):
    """Default depth, width, taper in Blender units: metres divided by the scene's unit scale."""
    scene = scene or bpy.context.scene
    scale = scene.unit_settings.scale_length if scene is not None else 1.0
    scale = scale if scale > 0 else 1.0
    return {
        "depth": DEFAULT_DEPTH_M / scale,
        "width": DEFAULT_WIDTH_M / scale,
        "taper": DEFAULT_TAPER_M / scale,
    }


def _unique_name(items, stem):
    names = {w.name for w in items}
    i = len(items) + 1
    while f"{stem} {i}" in names:
        i += 1
    return f"{stem} {i}"


def add_wrinkle(
    obj,
    points,
    *,
    vertices=None,
    name="",
    depth=None,
    width=None,
    taper=None,
    enabled=True,
    group="",
    old_width_of="",
):
    """Append a wrinkle to ``obj``'s list and make it active; returns the new list item.

    points: (p, 3) object-space control points in path order, p >= 2.
    vertices: optional (p,) vertex indices the points were picked on (hints, see ``blender.properties.wrinkles``).
    depth, width, taper: object units; ``None`` takes :func:`default_lengths`.
    group: the shape key the wrinkle goes into (:func:`group_key_name`).
    old_width_of: the entry whose line this one is at its old width (*Age Head*'s second shape of a
    line that widens with age; see :func:`old_width_twins`).
    """
    check_mesh_object(obj)
    wl = obj.headaging_wrinkles
    name = name or _unique_name(wl.items, "Wrinkle")
    P, _ = check_controls(points, name=name)
    hints = [-1] * len(P) if vertices is None else [int(i) for i in vertices]
    if len(hints) != len(P):
        raise HeadagingError(f"wrinkle {name!r}: {len(P)} points but {len(hints)} vertex indices")
    defaults = default_lengths()
    item = wl.items.add()
    item.name = name
    item.enabled = bool(enabled)
    item.group = str(group)
    item.old_width_of = str(old_width_of)
    item.depth = defaults["depth"] if depth is None else float(depth)
    item.width = defaults["width"] if width is None else float(width)
    item.taper = defaults["taper"] if taper is None else float(taper)
    for co, hint in zip(P.tolist(), hints):
        point = item.points.add()
        point.co = co
        point.vertex = max(hint, -1)
    wl.active_index = len(wl.items) - 1
    return item


def old_width_twins(obj):
    """``{name: young name}`` of ``obj``'s list entries that draw another entry's line at its old
    width (set by *Age Head*), for those whose young entry is still in the list."""
    items = obj.headaging_wrinkles.items
    return {w.name: w.old_width_of for w in items if w.old_width_of and w.old_width_of in items}


def selected_vertices_in_order(obj):
    """Edit mode: the selected vertices in selection order as ``(points (p, 3), indices)``.

    Positions are read from the ``Basis`` shape key when there is one (on an aged head the
    active key may be the displaced ``Wrinkles``). Raises when the order is not known.
    """
    if obj is None or obj.type != "MESH" or obj.mode != "EDIT":
        raise HeadagingError("Add Wrinkle works in Edit Mode on a mesh: select 2 or more vertices in order")
    bm = bmesh.from_edit_mesh(obj.data)
    history = [e for e in bm.select_history if isinstance(e, bmesh.types.BMVert) and e.select]
    selected = obj.data.total_vert_sel
    if len(history) < 2:
        raise HeadagingError(
            f"select 2 or more vertices one after another (click, then Shift+click): "
            f"the order sets the wrinkle's path ({len(history)} in the selection history)"
        )
    if selected > len(history):
        raise HeadagingError(
            f"{selected} vertices are selected but only {len(history)} have a known order "
            f"(box, lasso or select-all give none): select the control points one by one"
        )
    bm.verts.index_update()
    basis = bm.verts.layers.shape.get(BASIS_KEY)
    points = [tuple(v[basis]) if basis is not None else tuple(v.co) for v in history]
    return np.array(points, dtype=np.float64), [v.index for v in history]


def add_wrinkle_from_selection(obj, **kwargs):
    """Edit mode: add a wrinkle through the selected vertices in selection order (see :func:`add_wrinkle`)."""
    points, indices = selected_vertices_in_order(obj)
    return add_wrinkle(obj, points, vertices=indices, **kwargs)


def remove_wrinkle(obj, index=None):
    """Remove wrinkle ``index`` (default: the active one) from ``obj``'s list."""
    wl = obj.headaging_wrinkles
    index = wl.active_index if index is None else index
    if not 0 <= index < len(wl.items):
        raise HeadagingError(f"{obj.name} has no wrinkle number {index + 1} (it has {len(wl.items)})")
    wl.items.remove(index)
    wl.active_index = min(index, max(len(wl.items) - 1, 0))


def move_wrinkle(obj, index=None, direction="UP"):
    """Move wrinkle ``index`` (default: the active one) one place up or down; returns its new index."""
    wl = obj.headaging_wrinkles
    index = wl.active_index if index is None else index
    target = index - 1 if direction == "UP" else index + 1
    if not (0 <= index < len(wl.items) and 0 <= target < len(wl.items)):
        raise HeadagingError(
            f"cannot move wrinkle {index + 1} {direction.lower()} in a list of {len(wl.items)}"
        )
    wl.items.move(index, target)
    wl.active_index = target
    return target


# ----------------------------------------------------------------------------- spec files


def set_wrinkles_from_spec(obj, entries):
    """Replace ``obj``'s wrinkle list by parsed spec ``entries`` (see :func:`parse_spec`)."""
    check_mesh_object(obj)
    V = meshio.get_positions(source_mesh(obj))
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) if len(V) else 0.0
    for entry in entries:
        if "vertices" in entry:
            check_controls(vertices=entry["vertices"], name=entry["name"], n_verts=len(V))
        for key in ("depth", "width", "taper"):
            if entry[key] > diag:
                raise HeadagingError(
                    f"wrinkle {entry['name']!r}: {key} {entry[key]:g} is larger than the whole head "
                    f"(bounding-box diagonal {diag:g} in its units); nothing was changed"
                )
    obj.headaging_wrinkles.items.clear()
    for entry in entries:
        if "vertices" in entry:
            idx = entry["vertices"]
            points, hints = V[idx], idx
        else:
            points, hints = entry["points"], None
        item = obj.headaging_wrinkles.items.add()
        item.name, item.enabled, item.group = entry["name"], entry["enabled"], entry.get("group", "")
        item.depth, item.width, item.taper = entry["depth"], entry["width"], entry["taper"]
        for k, co in enumerate(np.asarray(points).tolist()):
            point = item.points.add()
            point.co = co
            point.vertex = hints[k] if hints else -1
    obj.headaging_wrinkles.active_index = 0


def wrinkle_specs(obj, V, V_shape=None):
    """The enabled wrinkles of ``obj`` as core ``WrinkleSpec`` objects, for a mesh with positions ``V``.

    A wrinkle whose points sit exactly on its picked vertices (of ``V``, or of ``V_shape``, the
    shape its keys give it) is given by those vertices, whatever the shape."""
    items = [w for w in obj.headaging_wrinkles.items if w.enabled]
    if not items:
        raise HeadagingError(
            f"{obj.name} has no enabled wrinkles: in Edit Mode select 2 or more vertices in order "
            f"and Add Wrinkle"
        )
    shapes = [np.asarray(V, dtype=np.float32)]
    if V_shape is not None and V_shape is not V:
        shapes.append(np.asarray(V_shape, dtype=np.float32))
    specs = []
    for w in items:
        for V32 in shapes:
            spec = spec_from_controls(
                w.name,
                [tuple(p.co) for p in w.points],
                [p.vertex for p in w.points],
                V32,
                depth=float(w.depth),
                width=float(w.width),
                taper=float(w.taper),
            )
            if spec.vertices is not None:
                break
        specs.append(spec)
    return specs


# ----------------------------------------------------------------------------- the shape drawn on


def head_shape(obj, src):
    """What the wrinkles are drawn on: ``(keys, V_basis, V_shape)``.

    keys: the object's shape keys other than headaging's wrinkle keys, cut to the vertices of
    ``src`` (a :class:`~..io.shape_keys.KeySnapshot`, or ``None``): they are put back, refined,
    after the mesh is. V_basis (n, 3): the rest positions of ``src``. V_shape (n, 3): the shape the
    keys give now (MPFB2's live macro keys: the character as shown), headaging's own keys left
    out; equal to V_basis without keys.
    """
    V_basis = meshio.get_positions(src)
    keys = shape_keys.without(shape_keys.snapshot(obj.data), drop=is_wrinkle_key, rows=len(V_basis))
    if keys is None:
        return None, V_basis, V_basis
    return keys, V_basis, shape_keys.mixed_positions(obj, keys, exclude=is_headaging_key)


def skin_prefix(fv, fs, n):
    """The MakeHuman skin prefix ``(vertices, faces)`` when helpers follow it, else ``None``."""
    match = hm08.match_hm08(fv, fs, n)
    if match is None or match.kind != "basemesh" or match.skin_vertex_count >= n:
        return None
    return match.skin_vertex_count, int(match.skin_faces.sum())


def check_on_skin(obj, specs, skin):
    for spec in specs:
        for i in spec.vertices if spec.vertices is not None else ():
            if int(i) >= skin[0]:
                raise HeadagingError(
                    f"wrinkle {spec.name!r}: vertex {int(i)} of {obj.name} is on a helper (eyes, lashes, "
                    f"teeth, tongue, joint cubes), not on the skin; pick skin vertices"
                )
