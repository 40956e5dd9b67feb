"""Wrinkle data stored on Blender objects: ``Object.headaging_wrinkles``.

Everything here is saved in the .blend file:

- the wrinkle list (name, enabled, group, depth, width, taper and the ordered control points);
- the remeshing option of *Apply Aging* (``remesh``: none, or re-triangulate the wrinkles' region
  along the principal curvature directions first, :mod:`headaging_addon.core.wrinkles.remeshed`)
  and its refinement method (``refine``: aligned or bisect, :mod:`headaging_addon.core.wrinkles.plan`);
- after *Apply Aging*, the aging record (``WrinkleAging.to_dict()`` as JSON) and a pointer
  to an untouched copy of the pre-aging mesh, so *Clear Aging* and re-applying work after
  save/load.

Control points are stored as **object-space positions** (``co``), plus the index of the
vertex they were picked on as a hint (``vertex``, -1 when none). At apply time the
positions are snapped to the closest surface point of the (original) mesh; only when every
hint still names a vertex at exactly the stored position are the vertices used directly.
So points survive topology edits (indices go stale, positions do not) and save/load.

Lengths are in the mesh's object units (``subtype='DISTANCE'``, ``unit='LENGTH'``: Blender
shows them in scene units; with an unscaled object the two agree).
"""

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ...core.wrinkles.plan import DEFAULT_METHOD
from .common import hidden_text, object_pointer, position_property, vertex_hint_property

#: Defaults in metres, for a real-size head (hm08 edges are 1-11 mm, median about 3.7 mm).
DEFAULT_DEPTH_M = 0.0004
DEFAULT_WIDTH_M = 0.003
DEFAULT_TAPER_M = 0.006


def _length(name, default, soft_max, description):
    """A wrinkle length in object units, shown in scene units (``soft_max`` in metres)."""
    return FloatProperty(
        name=name,
        default=default,
        soft_min=0.0,
        soft_max=soft_max,
        step=0.01,
        precision=5,
        subtype="DISTANCE",
        unit="LENGTH",
        description=description,
    )


class HEADAGING_PG_wrinkle_point(bpy.types.PropertyGroup):
    co: position_property("Control point in object space (snapped to the surface when applied)")
    vertex: vertex_hint_property("Vertex the point was picked on (a hint; -1 when none)")


class HEADAGING_PG_wrinkle(bpy.types.PropertyGroup):
    # ``name`` comes with PropertyGroup
    enabled: BoolProperty(name="Enabled", default=True, description="Include this wrinkle in Apply Aging")
    group: StringProperty(
        name="Group",
        default="",
        description="Shape key of this wrinkle: 'Wrinkles' for no group, 'Wrinkles: <group>' otherwise",
    )
    depth: _length(
        "Depth", DEFAULT_DEPTH_M, 0.005, "How far the skin beside the crease rises along the normal"
    )
    width: _length(
        "Width",
        DEFAULT_WIDTH_M,
        0.03,
        "Distance from the crease line to the outer edge of the affected band, on each side",
    )
    taper: _length(
        "Taper",
        DEFAULT_TAPER_M,
        0.05,
        "Length over which the depth fades to zero towards each end of the wrinkle",
    )
    points: CollectionProperty(type=HEADAGING_PG_wrinkle_point)
    old_width_of: StringProperty(
        name="Old Width Of",
        default="",
        description=(
            "Set by Age Head: the entry whose line this one draws at its old width (their two shape "
            "keys blend as the age grows); Bake as Maps keeps that young entry alone. Empty otherwise"
        ),
    )


class HEADAGING_PG_wrinkles(bpy.types.PropertyGroup):
    items: CollectionProperty(type=HEADAGING_PG_wrinkle)
    active_index: IntProperty(name="Active Wrinkle", default=0, min=0)
    remesh: EnumProperty(
        name="Remesh",
        items=(
            ("NONE", "None", "Refine the mesh as it is"),
            (
                "CURVATURE",
                "Curvature",
                "First re-triangulate the wrinkles' region so its edges follow the principal curvature "
                "directions (no vertex added or moved; recorded, so Transfer replays it)",
            ),
        ),
        default="NONE",
        description="Re-mesh the region the wrinkles cover before refining it",
    )
    refine: EnumProperty(
        name="Refine",
        items=(
            (
                "ALIGNED",
                "Aligned",
                "Cut the faces along the wrinkle line and the few rows its profile needs: the groove "
                "bottom lies on mesh edges, few vertices added",
            ),
            ("BISECT", "Bisect", "Split the band's edges down to a target length (more vertices)"),
        ),
        default=DEFAULT_METHOD.upper(),
        description="How the band around each wrinkle is refined before it is displaced",
    )
    record: hidden_text(
        "Aging Record", "JSON aging record of the last Apply/Transfer Aging (empty: not aged)"
    )
    source: hidden_text("Aged From", "Object the aging was transferred from (empty: its own wrinkles)")
    original_mesh: PointerProperty(
        type=bpy.types.Mesh,
        name="Original Mesh",
        options={"HIDDEN"},
        description="Copy of the mesh before aging (Clear Aging restores it)",
    )


classes = (HEADAGING_PG_wrinkle_point, HEADAGING_PG_wrinkle, HEADAGING_PG_wrinkles)


register, unregister = object_pointer("headaging_wrinkles", classes)
