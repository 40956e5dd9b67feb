"""Bring files aged by earlier headaging versions to the portable age control, on load.

Earlier versions stored the age in the add-on's PropertyGroup (``obj.headaging_age.years``):
their drivers and keyframes used the data path ``headaging_age.years``, which a Blender
without the add-on cannot resolve (the head renders young). When such a file is opened with
the add-on enabled, the persistent ``load_post`` handler registered here:

- retargets every driver variable reading ``headaging_age.years`` of an object to the custom
  property ``["headaging_age_years"]`` of the same object (shape-key drivers, the material's
  skin-mix driver, any other driver that read the age);
- moves every F-curve on ``headaging_age.years`` (the object's action, for its slot, and the
  actions of its NLA strips) to ``["headaging_age_years"]``, keyframes unchanged;
- gives each such object the custom property (with its UI range), carrying over the stored age
  (25 years, the old default, when none was stored).

It also marks *Age Head*'s old-width entries of the wrinkle list, which earlier versions told
apart by name alone (``<line> wide``, in a preset group, with the same vertices as ``<line>``):
their ``old_width_of`` is set to the young entry's name, as *Age Head* now does.

Linked data (from another .blend) is not editable and is left as it is: migrate the library
file itself. Nothing runs at import; :func:`migrate_file` can also be called by hand.
"""

import bpy
from bpy.app.handlers import persistent

from ..core.wrinkles.presets import PresetWrinkle
from .properties import age as age_props

OLD_PATH = "headaging_age.years"


def old_years(obj):
    """The age stored by an earlier version in ``obj.headaging_age`` (raw data), or None."""
    try:
        if hasattr(obj, "bl_system_properties_get"):  # 5.0: add-on data kept apart from custom properties
            store = obj.bl_system_properties_get()
        else:
            store = obj
        group = store.get("headaging_age") if store is not None else None
        value = group.get("years") if group is not None and hasattr(group, "get") else None
    except (AttributeError, KeyError, TypeError):
        return None
    return float(value) if isinstance(value, (int, float)) else None


def _animated_ids():
    """Every local ID of the file that can carry drivers (material node trees included)."""
    for collection in (
        bpy.data.objects,
        bpy.data.shape_keys,
        bpy.data.materials,
        bpy.data.node_groups,
        bpy.data.meshes,
        bpy.data.worlds,
        bpy.data.scenes,
    ):
        for block in collection:
            if block.library is None:
                yield block
                tree = getattr(block, "node_tree", None)
                if tree is not None:
                    yield tree


def _retarget_drivers(objects):
    """Point driver variables at ``AGE_PATH``; adds their target objects to ``objects``. Returns the count."""
    count = 0
    for block in _animated_ids():
        anim = block.animation_data
        if anim is None:
            continue
        for fcurve in anim.drivers:
            for var in fcurve.driver.variables:
                for target in var.targets:
                    obj = target.id
                    if target.data_path == OLD_PATH and isinstance(obj, bpy.types.Object):
                        if obj.library is not None:
                            continue
                        target.data_path = age_props.AGE_PATH
                        objects.add(obj)
                        count += 1
    return count


def _channel_fcurves(action, slot):
    """The F-curve collection of ``action`` for ``slot`` (None when the slot has no channels)."""
    from bpy_extras import anim_utils

    if action is None or slot is None or action.library is not None:
        return None
    bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    return None if bag is None else bag.fcurves


def _move_fcurves(obj):
    """Move ``obj``'s F-curves on ``OLD_PATH`` to ``AGE_PATH``. Returns how many were moved."""
    anim = obj.animation_data
    if anim is None:
        return 0
    pairs = [(anim.action, anim.action_slot)]
    pairs += [(s.action, s.action_slot) for track in anim.nla_tracks for s in track.strips]
    moved = 0
    for action, slot in pairs:
        fcurves = _channel_fcurves(action, slot)
        if fcurves is None:
            continue
        for fcurve in [f for f in fcurves if f.data_path == OLD_PATH]:
            if fcurves.find(age_props.AGE_PATH) is not None:
                fcurves.remove(fcurve)  # already animated on the new path: that one wins
            else:
                fcurve.data_path = age_props.AGE_PATH
            moved += 1
    return moved


def _mark_old_width_entries(obj):
    """Set ``old_width_of`` on ``obj``'s unmarked *Age Head* old-width entries; returns how many."""
    from .services.age import PRESET_GROUP_PREFIX

    items = getattr(obj, "headaging_wrinkles", None)
    items = items.items if items is not None else ()
    marked = 0
    for w in items:
        young = items.get(w.name.removesuffix(PresetWrinkle.WIDE_SUFFIX))
        if w.old_width_of or young is None or young == w or not w.group.startswith(PRESET_GROUP_PREFIX):
            continue
        if [p.vertex for p in w.points] == [p.vertex for p in young.points]:
            w.old_width_of = young.name
            marked += 1
    return marked


def migrate_file():
    """Migrate every local object of the open file (see the module notes).

    Returns ``{"objects": [names], "drivers": n, "fcurves": n, "old_width_entries": n}``; all
    empty/zero when the file needed nothing.
    """
    objects = set()
    drivers = _retarget_drivers(objects)
    fcurves = marked = 0
    for obj in bpy.data.objects:
        if obj.library is not None:
            continue
        marked += _mark_old_width_entries(obj) if obj.type == "MESH" else 0
        moved = _move_fcurves(obj)
        if moved:
            objects.add(obj)
            fcurves += moved
        elif obj.type == "MESH" and age_props.AGE_KEY not in obj and obj.headaging_age.schedule:
            objects.add(obj)  # prepared, its drivers already gone: still carry the age over
    for obj in objects:
        if age_props.AGE_KEY not in obj:
            stored = old_years(obj)
            age_props.write_years(obj, age_props.DEFAULT_YEARS if stored is None else stored)
        obj.update_tag()
    names = sorted(o.name for o in objects)
    return {"objects": names, "drivers": drivers, "fcurves": fcurves, "old_width_entries": marked}


@persistent
def _on_load(*_args):
    report = migrate_file()
    if report["objects"]:
        print(
            f"headaging: migrated the age control of {', '.join(report['objects'])} to "
            f"{age_props.AGE_PATH} ({report['drivers']} drivers, {report['fcurves']} F-curves)"
        )


def register():
    if _on_load not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(_on_load)


def unregister():
    if _on_load in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_on_load)
