"""The *Wrinkles* sub-panel of the Head Aging sidebar tab and its list."""

import bpy

from ...services import wrinkles as ws
from .base import SubPanel


class HEADAGING_UL_wrinkles(bpy.types.UIList):
    """One row per wrinkle: enabled, name, number of control points."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.prop(item, "enabled", text="")
        row.prop(item, "name", text="", emboss=False)
        row.label(text=f"{len(item.points)} pts")


class HEADAGING_PT_wrinkles(SubPanel, bpy.types.Panel):
    bl_label = "Wrinkles"

    def draw_panel(self, layout, obj):
        wl = obj.headaging_wrinkles

        row = layout.row()
        row.template_list("HEADAGING_UL_wrinkles", "", wl, "items", wl, "active_index", rows=4)
        col = row.column(align=True)
        col.operator("headaging.add_wrinkle", icon="ADD", text="")
        col.operator("headaging.remove_wrinkle", icon="REMOVE", text="")
        col.separator()
        col.operator("headaging.move_wrinkle", icon="TRIA_UP", text="").direction = "UP"
        col.operator("headaging.move_wrinkle", icon="TRIA_DOWN", text="").direction = "DOWN"
        if obj.mode == "EDIT":
            layout.label(text="Select vertices in order, then +", icon="INFO")

        if 0 <= wl.active_index < len(wl.items):
            item = wl.items[wl.active_index]
            col = layout.column(align=True)
            col.use_property_split = True
            col.prop(item, "depth")
            col.prop(item, "width")
            col.prop(item, "taper")
            col.prop(item, "group")
            if item.old_width_of:
                col.label(text=f"Old width of {item.old_width_of}", icon="LINKED")

        layout.separator()
        layout.prop(wl, "remesh")
        layout.prop(wl, "refine")
        row = layout.row(align=True)
        row.operator("headaging.apply_aging", icon="MOD_DISPLACE")
        row.operator("headaging.clear_aging", icon="LOOP_BACK", text="Clear")
        layout.operator("headaging.transfer_aging", icon="DUPLICATE")
        if ws.is_aged(obj):
            keys = obj.data.shape_keys
            for block in keys.key_blocks if keys else ():
                if ws.is_wrinkle_key(block.name):
                    layout.prop(block, "value", text=block.name, slider=True)
            if wl.source:
                layout.label(text=f"Aged from {wl.source}", icon="LINKED")


classes = (HEADAGING_UL_wrinkles, HEADAGING_PT_wrinkles)


register, unregister = bpy.utils.register_classes_factory(classes)
