"""An aged .blend renders at its age in a Blender without headaging.

``age --frames`` writes a head to a .blend; only that file is copied to another folder (the aged
PNG written beside the output stays behind), and a fresh bpy process that never imports
headaging opens it: the age is the custom property ``["headaging_age_years"]``, every driver is
a valid simple expression reading it, the key values follow the ages in the command's report at
each keyframe, the evaluated mesh is the shape-key mix those values give (and differs between
ages), setting the property re-ages the head, and the skin images are packed. The same check on
the plain process shows the failure an add-on property gives (see test_age_portable_migrate).
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_blends" / "hm08_head.blend"
TEXTURES = REPO / "sample_blends" / "textures"
FRAME_AGES = (30.0, 60.0, 90.0)  # --frames 30:90:30, frames 1..3
KEY = "headaging_age_years"

# Runs in a bpy process that does not import headaging: argv = [blend, out.json, ages_to_set...]
PLAIN_CHECK = r"""
import json, sys
import bpy
import numpy as np

blend, out, *ages = sys.argv[1:]
bpy.ops.wm.open_mainfile(filepath=blend, use_scripts=False)
head = bpy.data.objects["Head"]
keys = head.data.shape_keys.key_blocks

def positions(mesh):
    buf = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.attributes["position"].data.foreach_get("vector", buf)
    return buf.reshape(-1, 3).astype(np.float64)

def key_co(block):
    buf = np.empty(len(block.data) * 3, dtype=np.float32)
    block.data.foreach_get("co", buf)
    return buf.reshape(-1, 3).astype(np.float64)

basis = key_co(keys[0])
deltas = {k.name: key_co(k) - basis for k in keys[1:]}
mat = head.active_material
mix = mat.node_tree.nodes.get("Headaging Skin Mix")

def state():
    bpy.context.view_layer.update()
    ev = positions(head.evaluated_get(bpy.context.evaluated_depsgraph_get()).data)
    values = {k.name: k.value for k in keys[1:]}
    blend_of_values = basis + sum(v * deltas[n] for n, v in values.items())
    return {
        "years": head.get("headaging_age_years"),
        "values": values,
        "mix": None if mix is None else mix.inputs[0].default_value,
        "mix_error": float(np.abs(ev - blend_of_values).max()),
        "from_basis": float(np.abs(ev - basis).max()),
        "probe": ev[:: max(1, len(ev) // 500)].tolist(),
    }

drivers = []
for block in (head.data.shape_keys, mat.node_tree):
    for fc in block.animation_data.drivers:
        d = fc.driver
        drivers.append({
            "path": fc.data_path, "valid": bool(d.is_valid and fc.is_valid),
            "simple": d.is_simple_expression,
            "targets": [t.data_path for v in d.variables for t in v.targets],
        })
report = {
    "addon_loaded": "headaging_addon" in sys.modules or hasattr(bpy.types.Object, "headaging_age"),
    "keys": list(head.keys()),
    "ui": head.id_properties_ui(KEY).as_dict() if KEY in head else None,
    "drivers": drivers,
    "images": {i.name: {"packed": i.packed_file is not None, "size": list(i.size),
                         "pixels": len(i.pixels) > 0} for i in bpy.data.images if i.users},
    "frames": {},
    "set": {},
}
scene = bpy.context.scene
for frame in range(scene.frame_start, scene.frame_end + 1):
    scene.frame_set(frame)
    report["frames"][frame] = state()
if head.animation_data is not None:
    head.animation_data_clear()  # a plain user keys or sets the age: here, set it
for years in ages:
    if KEY in head:
        head[KEY] = float(years)
        head.update_tag()  # a custom property set from Python re-runs drivers once tagged
    report["set"][years] = state()
json.dump(report, open(out, "w"))
""".replace("KEY", repr(KEY))


def run_plain(blend, tmp_path, ages=(), python=None):
    """Open ``blend`` in a fresh bpy process without headaging; returns its report (dict)."""
    out = tmp_path / f"plain_{Path(blend).stem}.json"
    home = tmp_path / "home"
    home.mkdir(exist_ok=True)
    result = subprocess.run(
        [python or sys.executable, "-c", PLAIN_CHECK, str(blend), str(out), *map(str, ages)],
        cwd=tmp_path,  # headaging_addon is not importable from here
        env={"HOME": str(home), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(out.read_text())


def expected(report, years):
    """{shape key or "mix": value} the age command's report says each driver gives at ``years``."""

    def ramp(onset, full):
        return min(1.0, max(0.0, (years - onset) / (full - onset)))

    from headaging_addon.core.wrinkles.presets import width_weights

    base = report["base_age"]
    values = {}
    for w in report["wrinkles"]:  # a young- and an old-width key per line, blended (core.wrinkles.presets)
        if "shape_key_wide" in w:
            narrow, wide = width_weights(years, w["onset_age"], w["full_age"], w["width_dip"])
            values.update({w["shape_key"]: narrow, w["shape_key_wide"]: wide})
        else:
            values[w["shape_key"]] = ramp(w["onset_age"], w["full_age"])
    values[report["shape"]["shape_key"]] = ramp(base, 90.0)
    values["mix"] = ramp(base, 90.0)
    return values


def check_ages(state, report, years, tol=2e-3):
    """The plain process's key values and mix follow the drivers at ``years``; the evaluated mesh is their mix.

    ``tol`` covers the rounding of the onset ages in the report (2 decimals)."""
    want = expected(report, years)
    for name, value in state["values"].items():
        assert value == pytest.approx(want[name], abs=tol), (name, years)
    assert state["mix"] == pytest.approx(want["mix"], abs=1e-5)
    assert state["mix_error"] < 1e-4  # evaluated positions = Basis + sum(value * key delta)


@pytest.fixture(scope="module")
def aged(tmp_path_factory):
    """(copied .blend alone in another folder, the age command's report)."""
    work = tmp_path_factory.mktemp("portable")
    out, rep = work / "out" / "aged.blend", work / "R.json"
    out.parent.mkdir()  # outputs go into an existing folder (nothing is created when a command fails)
    args = [
        *("age", SAMPLE, "-o", out, "--years", 70, "--sex", "female", "--report", rep),
        *("--skin-young", TEXTURES / "demo_young_albedo.png"),
        *("--skin-ref", TEXTURES / "demo_aged_reference.png", "--frames", "30:90:30"),
    ]
    result = subprocess.run(
        [sys.executable, "-m", "headaging_addon", *map(str, args)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    elsewhere = work / "elsewhere"
    elsewhere.mkdir()
    copy = elsewhere / "aged.blend"
    shutil.copy(out, copy)
    shutil.rmtree(out.parent)  # the aged PNG beside the output is gone: only what is packed remains
    return copy, json.loads(rep.read_text())


@pytest.fixture(scope="module")
def plain(aged, tmp_path_factory):
    return run_plain(aged[0], tmp_path_factory.mktemp("plain"), ages=(40, 80))


def test_age_is_a_plain_custom_property(plain):
    assert not plain["addon_loaded"]
    assert KEY in plain["keys"]
    ui = plain["ui"]
    assert (ui["min"], ui["max"], ui["default"]) == (20.0, 90.0, 25.0)
    assert "age" in ui["description"].lower()


def test_every_driver_is_a_valid_simple_expression_on_the_property(plain, aged):
    drivers = plain["drivers"]
    report = aged[1]
    keys = sum(1 + ("shape_key_wide" in w) for w in report["wrinkles"])
    assert keys == 2 * len(report["wrinkles"])  # every preset line widens with age: two keys
    assert len(drivers) == keys + 2  # wrinkle keys, the age shape, the skin mix
    for d in drivers:
        assert d["valid"] and d["simple"], d
        assert d["targets"] == [f'["{KEY}"]'], d


def test_keyframed_ages_play_without_the_addon(plain, aged):
    report = aged[1]
    frames = plain["frames"]
    assert sorted(map(int, frames)) == [1, 2, 3]
    for frame, years in zip(("1", "2", "3"), FRAME_AGES):
        state = frames[frame]
        assert state["years"] == pytest.approx(years)
        check_ages(state, report, years)
    young, old = frames["1"], frames["3"]
    assert old["from_basis"] > young["from_basis"] > 0  # 30 years already shows the shape key
    moved = max(abs(a - b) for p, q in zip(young["probe"], old["probe"]) for a, b in zip(p, q))
    assert moved > 1e-3  # the head is older at frame 3 than at frame 1


def test_setting_the_property_reages_without_the_addon(plain, aged):
    report = aged[1]
    for years in ("40", "80"):
        state = plain["set"][years]
        assert state["years"] == pytest.approx(float(years))
        check_ages(state, report, float(years))
    assert plain["set"]["80"]["from_basis"] > plain["set"]["40"]["from_basis"]


def test_skin_images_are_packed(plain, aged):
    images = plain["images"]
    aged_name = aged[1]["skin"]["aged"]
    assert aged_name in images and aged[1]["skin"]["young"] in images
    for name, image in images.items():
        assert image["packed"] and image["pixels"] and image["size"] == [2048, 2048], name  # the demo skins


# -- files aged by earlier versions (age in the add-on's PropertyGroup) ---------------------------

# The age settings as earlier versions registered them; argv = [new.blend, keyed.blend, static.blend].
# It turns a head aged by this version into what earlier versions wrote: drivers reading
# headaging_age.years, keyframes inserted on headaging_age.years, no custom property.
MAKE_EARLIER = r"""
import os, sys
import bpy
from bpy.props import FloatProperty, PointerProperty, StringProperty

class HEADAGING_PG_age(bpy.types.PropertyGroup):
    years: FloatProperty(name="Age", default=25.0, min=20.0, max=90.0)
    schedule: StringProperty(name="Schedule", default="")

bpy.utils.register_class(HEADAGING_PG_age)
bpy.types.Object.headaging_age = PointerProperty(type=HEADAGING_PG_age)
src, keyed, static = sys.argv[1:]
bpy.ops.wm.open_mainfile(filepath=src)
head = bpy.data.objects["Head"]
assert head.headaging_age.schedule
for block in (head.data.shape_keys, head.active_material.node_tree):
    for fc in block.animation_data.drivers:
        for var in fc.driver.variables:
            for target in var.targets:
                target.data_path = "headaging_age.years"
head.animation_data_clear()
del head["headaging_age_years"]
for frame, years in ((1, 30.0), (2, 60.0), (3, 90.0)):
    head.headaging_age.years = years
    head.keyframe_insert("headaging_age.years", frame=frame)
head.headaging_age.years = 61.0
bpy.ops.wm.save_as_mainfile(filepath=keyed)
head.animation_data_clear()
head.headaging_age.years = 61.0
bpy.ops.wm.save_as_mainfile(filepath=static)
del bpy.types.Object.headaging_age
bpy.utils.unregister_class(HEADAGING_PG_age)
sys.stdout.flush()
os._exit(0)
"""
STORED_YEARS = 61.0


@pytest.fixture(scope="module")
def earlier(aged, tmp_path_factory):
    """(keyframed earlier file, earlier file with the age 61 stored and no animation)."""
    work = tmp_path_factory.mktemp("earlier")
    keyed, static = work / "keyed.blend", work / "static.blend"
    result = subprocess.run(
        [sys.executable, "-c", MAKE_EARLIER, str(aged[0]), str(keyed), str(static)],
        cwd=work,
        env={"HOME": str(work), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return keyed, static


def _fcurve_paths(obj):
    from bpy_extras import anim_utils

    anim = obj.animation_data
    bag = anim_utils.action_get_channelbag_for_slot(anim.action, anim.action_slot)
    return [f.data_path for f in bag.fcurves]


def _driver_targets(head):
    return {
        t.data_path
        for block in (head.data.shape_keys, head.active_material.node_tree)
        for fc in block.animation_data.drivers
        for var in fc.driver.variables
        for t in var.targets
    }


def test_earlier_file_renders_young_without_the_addon(earlier, tmp_path):
    """What the migration is for: without the add-on, the earlier file's drivers cannot read the age."""
    state = run_plain(earlier[0], tmp_path)
    assert KEY not in state["keys"]
    assert all(d["targets"] == ["headaging_age.years"] for d in state["drivers"])
    assert not any(d["valid"] for d in state["drivers"])  # measured on 4.5 and 5.0 alike
    for frame in state["frames"].values():  # young at every frame
        assert frame["from_basis"] == 0.0 and not any(frame["values"].values())


def test_keyframed_earlier_file_is_migrated_on_load(fresh_blend, earlier, aged, tmp_path, capfd):
    from headaging_addon.blender import migrate

    bpy = fresh_blend
    assert migrate._on_load in bpy.app.handlers.load_post
    capfd.readouterr()
    bpy.ops.wm.open_mainfile(filepath=str(earlier[0]))
    assert "headaging: migrated the age control of Head" in capfd.readouterr().out
    head = bpy.data.objects["Head"]
    assert _driver_targets(head) == {f'["{KEY}"]'}
    assert _fcurve_paths(head) == [f'["{KEY}"]']
    for frame, years in zip((1, 2, 3), FRAME_AGES):
        bpy.context.scene.frame_set(frame)
        assert head[KEY] == pytest.approx(years) and head.headaging_age.years == pytest.approx(years)
        want = expected(aged[1], years)
        for block in head.data.shape_keys.key_blocks[1:]:
            assert block.value == pytest.approx(want[block.name], abs=2e-3), (block.name, years)
    assert migrate.migrate_file() == {
        "objects": [],
        "drivers": 0,
        "fcurves": 0,
        "old_width_entries": 0,
    }  # nothing left to do
    migrated = tmp_path / "migrated.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(migrated))
    plain = run_plain(migrated, tmp_path, ages=(45,))
    for d in plain["drivers"]:
        assert d["valid"] and d["simple"] and d["targets"] == [f'["{KEY}"]'], d
    for frame, years in zip(("1", "2", "3"), FRAME_AGES):
        check_ages(plain["frames"][frame], aged[1], years)
    check_ages(plain["set"]["45"], aged[1], 45.0)


def test_stored_age_of_an_earlier_file_is_carried_over(fresh_blend, earlier, aged):
    bpy = fresh_blend
    bpy.ops.wm.open_mainfile(filepath=str(earlier[1]))
    head = bpy.data.objects["Head"]
    assert head[KEY] == pytest.approx(STORED_YEARS)
    assert head.id_properties_ui(KEY).as_dict()["max"] == 90.0
    bpy.context.view_layer.update()
    want = expected(aged[1], STORED_YEARS)
    for block in head.data.shape_keys.key_blocks[1:]:
        assert block.value == pytest.approx(want[block.name], abs=2e-3), block.name


def test_set_age_migrates_a_file_opened_before_the_addon(fresh_blend, earlier, aged):
    """The add-on enabled after the file was opened (no load_post then): the services migrate first."""
    from headaging_addon.blender import migrate
    from headaging_addon.blender.services import age as age_service

    bpy = fresh_blend
    migrate.unregister()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(earlier[1]))
    finally:
        migrate.register()
    head = bpy.data.objects["Head"]
    assert KEY not in head and _driver_targets(head) == {"headaging_age.years"}
    age_service.set_age(head, 50)
    assert _driver_targets(head) == {f'["{KEY}"]'} and head[KEY] == 50.0
    bpy.context.view_layer.update()
    want = expected(aged[1], 50.0)
    for block in head.data.shape_keys.key_blocks[1:]:
        assert block.value == pytest.approx(want[block.name], abs=2e-3), block.name


def test_pack_images_packs_what_it_can_and_names_missing_files(fresh_blend, tmp_path):
    from headaging_addon.blender.io import image as imageio
    from headaging_addon.blender.services import texture as texture_service

    bpy = fresh_blend
    present = tmp_path / "skin.png"
    imageio.write_image(str(present), np.full((8, 8, 3), 0.5, np.float32))
    good = bpy.data.images.load(str(present))
    lost = bpy.data.images.load(str(present))
    lost.name, lost.filepath = "lost", str(tmp_path / "gone.png")
    for img in (good, lost):
        img.use_fake_user = True
    warnings = texture_service.pack_images()
    assert good.packed_file is not None and lost.packed_file is None
    assert warnings == [f"image 'lost' not packed: file not found: {tmp_path / 'gone.png'}"]
