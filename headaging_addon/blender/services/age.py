"""Age in years as one control: prepare a head once, then re-blend by age.

    from headaging_addon.blender.services import age as age_service
    report = age_service.prepare_age(head, sex="male", base_age=25, skin_reference="old.png")
    report["warnings"]                   # non-fatal findings, one line each
    age_service.set_age(head, 70)        # head["headaging_age_years"] = 70.0
    age_service.keyframe_age(head, frame=1, years=30)

*Prepare* (the *Age Head* operator, the ``age`` and ``demo`` commands) computes, once:

1. the region wrinkle presets (:mod:`headaging_addon.core.wrinkles.presets`) placed from the
   head's landmarks, added to its wrinkle list (ordinary, editable wrinkles, one group each)
   and applied at full depth in one refinement: per line a key at its young width,
   ``Wrinkles: preset <name>``, and one at its old width, ``Wrinkles: preset <name> wide`` (the
   same line, list entry ``<name> wide``);
2. the anthropometric shape key ``Age <base>→90`` (:mod:`.shape`): measured changes
   per decade are linear in age, so one key at the oldest age, scaled, gives every age between;
3. the aged skin texture (:mod:`.texture`) when a reference image is given, blended in
   by the material's ``Headaging Skin Mix`` node.

Then drivers (simple expressions: they run without Python script auto-execution) map the
age, the plain custom property ``obj["headaging_age_years"]`` (:mod:`..properties.age`), to
each key value and to the mix factor:

- shape: ``(age - base) / (90 - base)``, clamped to 0..1;
- each line: with ``s`` its depth fraction (0 up to its onset age, rising linearly to 1 at its
  full-depth age), the young-width key gets ``s (1 - s) c`` and the old-width key ``s^2 c``, with
  ``c = 1 / (1 - s (1 - s) (a + b s))`` correcting the crest of the blend
  (:func:`~headaging_addon.core.wrinkles.presets.width_weights`): the crease deepens as ``s`` and
  widens from its young to its old width (why two keys: the presets module's notes). Lines whose
  width does not grow, and heads prepared by earlier versions, have one key ramped by ``s``;
- skin: like the shape, from the modelled age to 90.

Setting the age therefore changes only key values and one material factor. Custom properties
and drivers are Blender's own data: a saved head ages the same in a Blender without headaging
(setting the property there from Python needs ``obj.update_tag()``, as any custom property does).
"""

from __future__ import annotations

import json
import os
import time

import bpy

from ...core import demographics
from ...core import mesh as cmesh
from ...core.demographics import AGE_MAX, AGE_MIN
from ...core.errors import HeadagingError
from ...core.wrinkles import presets as wp
from ..io import mesh as meshio
from ..properties.age import AGE_KEY, AGE_PATH, read_years, write_years
from ..registration import ensure_registered  # noqa: F401 (part of the service API)
from . import texture

PRESET_GROUP_PREFIX = "preset "
DRIVER_VAR = "age"


def check_age(years, what="age"):
    if not AGE_MIN <= float(years) <= AGE_MAX:
        raise HeadagingError(f"{what} must be between {AGE_MIN:g} and {AGE_MAX:g} years, got {years:g}")
    return float(years)


def _num(x, digits=5):
    """Short decimal text of ``x`` (driver expressions are cut at 255 characters)."""
    text = f"{x:.{digits}f}".rstrip("0").rstrip(".")
    return text if text not in ("", "-0") else "0"


def driver_expression(onset, full, blend=None, dip=(0.0, 0.0)):
    """Simple-expression driver text: the ramp ``s`` (0 at ``onset`` years, 1 at ``full``, clamped),
    or with ``blend`` "narrow" / "wide" that line's share of the width blend (see the module notes;
    ``dip`` the ``(a, b)`` of :func:`~headaging_addon.core.wrinkles.presets.width_dip`).

    Only arithmetic and ``clamp``: Blender evaluates it without Python (``is_simple_expression``);
    the blend is written compactly to stay within Blender's 255 characters of expression text.
    """
    if blend is None:
        return f"clamp(({DRIVER_VAR} - {onset:.6f}) / {full - onset:.6f}, 0.0, 1.0)"
    s = f"clamp(({DRIVER_VAR}-{_num(onset)})/{_num(full - onset)},0,1)"
    a, b = dip
    share = f"{s}*(1-{s})" if blend == "narrow" else f"{s}*{s}"
    text = f"{share}/(1-{s}*(1-{s})*({_num(a)}+{_num(b)}*{s}))"
    if len(text) > 255:  # Blender would cut it and fall back to Python (a bug if it ever happens)
        raise RuntimeError(f"driver expression of {len(text)} characters: {text}")
    return text


def schedule_value(entry, years):
    """The value a schedule entry takes at ``years`` (what its driver computes)."""
    blend = entry.get("blend")  # absent in schedules written by earlier versions: the plain ramp
    if blend is None:
        return wp.depth_fraction(years, entry["onset"], entry["full"])
    narrow, wide = wp.width_weights(years, entry["onset"], entry["full"], tuple(entry.get("dip", (0, 0))))
    return narrow if blend == "narrow" else wide


def add_age_driver(id_block, data_path, obj, onset, full, index=-1, expression=None):
    """Drive ``id_block.data_path`` (optionally item ``index``) by ``obj``'s age property: 0 at
    ``onset`` years, 1 at ``full``, clamped (or ``expression``, text in the driver variable
    ``age``); a simple expression, so no Python auto-run is needed."""
    fcurve = id_block.driver_add(data_path, index) if index >= 0 else id_block.driver_add(data_path)
    driver = fcurve.driver
    driver.type = "SCRIPTED"
    for var in list(driver.variables):
        driver.variables.remove(var)
    var = driver.variables.new()
    var.name = DRIVER_VAR
    var.type = "SINGLE_PROP"
    var.targets[0].id_type = "OBJECT"
    var.targets[0].id = obj
    var.targets[0].data_path = AGE_PATH
    driver.expression = expression or driver_expression(onset, full)
    for mod in list(fcurve.modifiers):  # driver_add gives a Generator modifier: identity, but keep it clean
        fcurve.modifiers.remove(mod)
    return fcurve


def _remove_drivers(obj):
    schedule = json.loads(obj.headaging_age.schedule or "[]")
    keys = obj.data.shape_keys
    for entry in schedule:
        if entry["kind"] == "shape_key" and keys is not None and keys.animation_data:
            block = keys.key_blocks.get(entry["name"])
            if block is not None:
                block.driver_remove("value")
        elif entry["kind"] == "material":
            mat = bpy.data.materials.get(entry["name"])
            mix = mat.node_tree.nodes.get(entry["node"]) if mat and mat.node_tree else None
            if mix is not None:
                mix.inputs[0].driver_remove("default_value")
    obj.headaging_age.schedule = ""


def clear_age(obj):
    """Remove what :func:`prepare_age` made: drivers, the age and wrinkle shape keys, the preset wrinkles.

    The mesh gets its pre-aging geometry back (wrinkle Clear Aging); the aged skin texture stays
    in the file with its mix factor at 0.
    """
    from . import wrinkles as ws

    ensure_registered()
    schedule = json.loads(obj.headaging_age.schedule or "[]")
    _remove_drivers(obj)
    for entry in schedule:
        if entry["kind"] == "material":
            mat = bpy.data.materials.get(entry["name"])
            mix = mat.node_tree.nodes.get(entry["node"]) if mat and mat.node_tree else None
            if mix is not None:
                mix.inputs[0].default_value = 0.0
    if obj.data.shape_keys is not None:
        for entry in schedule:
            block = (
                obj.data.shape_keys.key_blocks.get(entry["name"]) if entry["kind"] == "shape_key" else None
            )
            if block is not None and not block.name.startswith(ws.SHAPE_KEY):
                obj.shape_key_remove(block)
    if ws.is_aged(obj):
        ws.clear_aging(obj)
    items = obj.headaging_wrinkles.items
    for i in reversed(range(len(items))):
        if items[i].group.startswith(PRESET_GROUP_PREFIX):
            items.remove(i)


def _landmarks(obj):
    from . import shape as ss

    if not len(obj.headaging_landmarks.items):
        ss.load_hm08_landmarks(obj)  # raises naming the vertex count when this is not hm08
    return ss.get_landmarks(obj)


def _apply_presets(obj, report, progress, refine, attempts=6):
    """Apply Aging; a preset deeper than its line allows (fold check) is made shallower and retried.

    Presets have one depth per region, and a few lines land on tighter curvature on some heads:
    those get 90 % of their largest safe depth instead of failing the whole head (reported in
    ``report["depth_reduced"]`` and as a warning). The young- and old-width shapes of a line keep
    one depth (both are reduced).
    """
    from ...core.wrinkles.plan import FoldOverError
    from . import wrinkles as ws

    report["depth_reduced"] = {}
    for _ in range(attempts):
        try:
            return ws.apply_aging(obj, progress=progress, refine=refine)
        except FoldOverError as exc:
            item = obj.headaging_wrinkles.items.get(exc.wrinkle)
            if item is None or not exc.safe_depth:
                raise
            depth = 0.9 * exc.safe_depth
            line = item.old_width_of or item.name
            for twin in obj.headaging_wrinkles.items:
                if line in (twin.name, twin.old_width_of) and twin.group.startswith(PRESET_GROUP_PREFIX):
                    twin.depth = min(twin.depth, depth)
            report["depth_reduced"][exc.wrinkle] = item.depth
            report["warnings"].append(
                f"wrinkle preset {exc.wrinkle}: depth reduced to {item.depth:.4g} (fold check)"
            )
    return ws.apply_aging(obj, progress=progress, refine=refine)


def _check_inputs(obj, base_age, sex, skin_reference):
    """Validate before anything changes; returns ``(base_age, sex_code)``."""
    from . import wrinkles as ws

    if obj is None or obj.type != "MESH":
        raise HeadagingError("select a mesh object (the head)")
    ws.check_editable(obj)
    base_age = check_age(base_age, "the modelled age")
    if base_age >= AGE_MAX:  # the drivers ramp from the modelled age to AGE_MAX
        raise HeadagingError(f"the modelled age must be below {AGE_MAX:g} years, got {base_age:g}")
    sex_code = demographics.sex_code(sex)
    if skin_reference and not os.path.isfile(bpy.path.abspath(skin_reference)):
        raise HeadagingError(f"skin reference image not found: {skin_reference}")
    return base_age, sex_code


def _check_units(obj, landmarks):
    """Refuse a head whose size does not fit its unit scale, before any work (a decimetre head
    read as metres would be refined toward millions of vertices before failing)."""
    from ...core.shape import units
    from . import shape as ss

    V = ss.shape_positions(obj)
    P = {k: V[i] for k, i in landmarks.items()}
    units.check_scale(P, 1000.0 * ss.metres_per_unit(obj), "the scene's unit scale times the object's scale")


def _wrinkle_step(obj, sex, seed, presets, landmarks, report, schedule, progress, refine):
    """Place the region presets, add them as wrinkles and apply them at full depth in one refinement
    by method ``refine`` (two keys per line that widens with age, young and old width; one key
    otherwise)."""
    from . import shape as ss
    from . import wrinkles as ws

    V = ss.shape_positions(obj)  # the shape as shown (MPFB2's macro keys mixed in)
    fv, fs = meshio.get_faces(obj.data)
    N = meshio.get_normals(obj.data) if obj.data.shape_keys is None else cmesh.vertex_normals(V, fv, fs)
    skin = ws.skin_prefix(fv, fs, len(V))
    if skin is not None:  # presets on the skin only, never on a lash or an eye
        V, N = V[: skin[0]], N[: skin[0]]
    wrinkles, skipped = wp.preset_wrinkles(
        V, N, landmarks, sex, metres_per_unit=ss.metres_per_unit(obj), seed=seed, presets=presets
    )
    report["presets_skipped"] = {k: f"missing landmarks: {', '.join(v)}" for k, v in skipped.items()}
    report["warnings"] += [
        f"wrinkle preset {k} skipped: {why}" for k, why in report["presets_skipped"].items()
    ]
    for w in wrinkles:
        shapes = [(w.name, w.width, "")] + ([(w.wide_name, w.width_old, w.name)] if w.grows else [])
        for name, width, young in shapes:
            ws.add_wrinkle(
                obj, V[w.vertices], vertices=w.vertices, name=name, group=PRESET_GROUP_PREFIX + name,
                depth=w.depth, width=width, taper=w.taper, old_width_of=young,
            )  # fmt: skip
    report["wrinkles"] = []
    if not wrinkles:
        return
    aging = _apply_presets(obj, report, progress, refine)
    report["wrinkle_aging"] = {k: aging[k] for k in aging if k not in ("wrinkles", "warnings")}
    report["refine"] = aging["refine"]["method"]  # the one that ran (bisection when the cut was refused)
    report["warnings"] += aging.get("warnings", [])
    for w in wrinkles:
        report["wrinkles"].append(_schedule_line(obj, w, schedule))


def _schedule_line(obj, w, schedule):
    """Schedule the key(s) of preset line ``w``; returns its report row."""
    from . import wrinkles as ws

    key = ws.group_key_name(PRESET_GROUP_PREFIX + w.name)
    entry = {"kind": "shape_key", "name": key, "onset": w.onset_age, "full": w.full_age, "preset": w.preset}
    row = {
        "name": w.name,
        "preset": w.preset,
        "shape_key": key,
        "onset_age": round(w.onset_age, 2),
        "full_age": w.full_age,
        "depth": obj.headaging_wrinkles.items[w.name].depth,  # after any fold-check reduction
        "width": w.width,
    }
    if not w.grows:
        schedule.append(entry)
        return row
    wide = ws.group_key_name(PRESET_GROUP_PREFIX + w.wide_name)
    dip = [round(x, 5) for x in w.dip()]  # as the driver text has them
    schedule.append(dict(entry, blend="narrow", dip=dip))
    schedule.append(dict(entry, name=wide, blend="wide", dip=dip))
    row.update(shape_key_wide=wide, width_old=w.width_old, width_dip=dip)
    return row


def _shape_step(obj, sex, base_age, report, schedule):
    """The anthropometric shape: one key at the oldest age, driven from the modelled age."""
    from . import shape as ss

    key = ss.age_shape(obj, sex, base_age, AGE_MAX, value=0.0)
    schedule.append({"kind": "shape_key", "name": key, "onset": base_age, "full": AGE_MAX})
    shape_report = ss.last_report(obj)
    report["shape"] = {"shape_key": key, "report": shape_report}
    report["warnings"] += shape_report.get("warnings", [])


def _skin_step(obj, skin_reference, sigma, base_age, report, schedule):
    """The aged skin texture (mix factor 0, driven), or a note that it was skipped."""
    if not skin_reference:
        report["skin"] = {"skipped": "no skin reference image given"}
        report["warnings"].append("skin aging skipped: no skin reference image given")
        return
    skin = texture.age_texture(obj, skin_reference, sigma, strength=0.0)
    schedule.append(
        {
            "kind": "material",
            "name": skin["material"],
            "node": texture.MIX_NODE,
            "onset": base_age,
            "full": AGE_MAX,
        }
    )
    report["skin"] = skin
    report["warnings"] += skin["warnings"]


def _drive(obj, schedule):
    """One driver on the age custom property (``AGE_PATH``) per schedule entry."""
    keys = obj.data.shape_keys
    for entry in schedule:
        if entry["kind"] == "shape_key":
            text = driver_expression(
                entry["onset"], entry["full"], entry.get("blend"), entry.get("dip", (0, 0))
            )
            add_age_driver(
                keys.key_blocks[entry["name"]], "value", obj, entry["onset"], entry["full"], expression=text
            )
        else:
            mix = bpy.data.materials[entry["name"]].node_tree.nodes[entry["node"]]
            add_age_driver(mix.inputs[0], "default_value", obj, entry["onset"], entry["full"])


def prepare_age(
    obj,
    *,
    sex="male",
    base_age=25.0,
    seed=0,
    skin_reference=None,
    sigma=12.0,
    presets=wp.PRESETS,
    progress=None,
    refine=None,
):
    """Prepare ``obj`` for the age control (see the module notes). Returns a JSON-ready report.

    ``sex`` "male"/"female"; ``base_age`` the modelled age in years; ``skin_reference`` an
    aged image in the head's UV layout (None: no skin aging); ``sigma`` its detail size in
    pixels; ``progress(fraction, message)`` is called along the way; ``refine`` "aligned"/"bisect"
    (None: ``headaging_wrinkles.refine``). The report holds ``refine`` (the method run), the
    wrinkles, the shape key, the skin result and ``"warnings"`` (one line per non-fatal finding).

    Validates first (mesh object, editable, landmarks, ages, the skin reference file); on a
    failure later on, everything done so far is undone before the error propagates.
    """
    from . import wrinkles as ws

    ensure_registered()
    started = time.perf_counter()
    base_age, sex_code = _check_inputs(obj, base_age, sex, skin_reference)
    method = ws.refine_method(obj, refine)
    if obj.headaging_age.schedule:
        clear_age(obj)
    ours = [k.name for k in obj.data.shape_keys.key_blocks] if obj.data.shape_keys else []
    ours = [name for name in ours if ws.is_headaging_key(name)]
    if ours:  # the user's own keys (MPFB2's macro keys) are kept; headaging's come from this run only
        raise HeadagingError(
            f"{obj.name} already has headaging shape keys ({', '.join(ours)}): Clear Aging first"
        )
    landmarks = _landmarks(obj)
    _check_units(obj, landmarks)
    report = {"object": obj.name, "sex": sex_code, "base_age": base_age, "max_age": AGE_MAX, "seed": seed}
    report.update(refine=method, warnings=[])
    schedule = []

    def step(fraction, message=""):
        if progress:
            progress(fraction, message)

    try:
        step(0.0, "placing wrinkle presets")
        _wrinkle_step(
            obj,
            sex,
            seed,
            presets,
            landmarks,
            report,
            schedule,
            lambda f, m="": step(0.05 + 0.6 * f, m),
            method,
        )
        step(0.7, "anthropometric shape")
        _shape_step(obj, sex, base_age, report, schedule)
        step(0.85, "skin texture")
        _skin_step(obj, skin_reference, sigma, base_age, report, schedule)
        _drive(obj, schedule)
    except Exception:
        obj.headaging_age.schedule = json.dumps(schedule)
        clear_age(obj)
        raise
    settings = obj.headaging_age
    settings.schedule = json.dumps(schedule)
    settings.sex = "MALE" if sex_code == "M" else "FEMALE"
    settings.base_age = base_age
    settings.seed = seed
    settings.skin_reference = skin_reference or ""
    settings.sigma = sigma
    write_years(obj, base_age)
    step(1.0, "done")
    report["seconds"] = round(time.perf_counter() - started, 3)
    return report


def _migrated(obj):
    """Bring ``obj`` to the custom-property age control when it still has an earlier version's
    (the add-on was enabled after the file was opened, so the load handler did not see it)."""
    if AGE_KEY not in obj and obj.headaging_age.schedule:
        from .. import migrate

        migrate.migrate_file()


def set_age(obj, years):
    """Store ``years`` in ``obj["headaging_age_years"]``; the drivers re-blend on the next depsgraph update."""
    years = check_age(years)
    _migrated(obj)
    write_years(obj, years)  # also tags the object: a custom property set from Python does not


def get_age(obj):
    """The head's stored age in years (25 when it has none); animated: the value at the current frame."""
    return read_years(obj)


def keyframe_age(obj, frame, years=None):
    """Keyframe the age custom property at ``frame`` (after setting it to ``years`` when given).

    Keyframes live on ``obj["headaging_age_years"]``, where a Blender without the add-on plays them.
    """
    if years is not None:
        set_age(obj, years)
    else:
        _migrated(obj)
        write_years(obj, read_years(obj))  # makes the property when it is missing
    obj.keyframe_insert(AGE_PATH, frame=frame)


def expected_values(obj, years):
    """``{name: value}`` every driven key/factor should take at ``years`` (for checks and reports)."""
    schedule = json.loads(obj.headaging_age.schedule or "[]")
    return {e["name"]: schedule_value(e, years) for e in schedule}
