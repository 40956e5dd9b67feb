"""The age control on the real hm08 head: drivers, keyframes, skin mix, bad input, save/reload, clear.

One head is prepared per module (a subset of presets to keep it fast) and saved to a temporary
.blend; each test opens that file, so ``fresh_blend``'s reset does not cost a new prepare.
"""

import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_blends" / "hm08_head.blend"
TEXTURES = REPO / "sample_blends" / "textures"
PRESETS = ("forehead", "crows_feet", "nasolabial")
MIX_NODE = "Headaging Skin Mix"


def _positions(mesh):
    out = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.attributes["position"].data.foreach_get("vector", out)
    return out.reshape(-1, 3)


def _evaluated_positions(bpy, obj):
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return _positions(obj.evaluated_get(depsgraph).data).astype(np.float64)


def _open(bpy, path):
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.data.objects["Head"]


def _key_values(obj):
    return {k.name: k.value for k in obj.data.shape_keys.key_blocks[1:]}


def _mix_factor(obj):
    from headaging_addon.blender.services import texture as texture_service

    mix = obj.active_material.node_tree.nodes.get(texture_service.MIX_NODE)
    return None if mix is None else mix.inputs[0].default_value


@pytest.fixture(scope="module")
def prepared(addon, bpy_module, tmp_path_factory):
    """(path of the prepared .blend, prepare report, original vertex positions)."""
    from headaging_addon.blender.services import age as age_service
    from headaging_addon.blender.services import texture as texture_service

    bpy = bpy_module
    head = _open(bpy, SAMPLE)
    original = _positions(head.data).copy()
    path = tmp_path_factory.mktemp("age") / "prepared.blend"
    bpy.ops.wm.save_as_mainfile(
        filepath=str(path)
    )  # the aged texture is saved beside the .blend: not in the repo
    head = bpy.data.objects["Head"]
    texture_service.use_image_texture(head, str(TEXTURES / "demo_young_albedo.png"))
    report = age_service.prepare_age(
        head,
        sex="female",
        base_age=25,
        seed=1,
        presets=PRESETS,
        skin_reference=str(TEXTURES / "demo_aged_reference.png"),
    )
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path, report, original


@pytest.fixture
def head(fresh_blend, prepared):
    return _open(fresh_blend, prepared[0])


def _schedule(obj):
    return json.loads(obj.headaging_age.schedule)


def test_onset_monotonic_and_expected(fresh_blend, head):
    from headaging_addon.blender.services import age as age_service

    bpy = fresh_blend
    schedule = _schedule(head)
    wrinkle_keys = [e for e in schedule if e["kind"] == "shape_key" and "preset" in e]
    assert {e["preset"] for e in wrinkle_keys} == set(PRESETS)
    narrow = {e["name"] for e in wrinkle_keys if e.get("blend") == "narrow"}
    assert len(narrow) == len(wrinkle_keys) / 2  # every preset line: a young and an old width key
    for entry in wrinkle_keys:
        assert entry["onset"] > 20.0
        age_service.set_age(head, max(20.0, entry["onset"] - 1.0))
        bpy.context.view_layer.update()
        assert head.data.shape_keys.key_blocks[entry["name"]].value == 0.0
    previous = None
    for years in range(20, 91, 5):
        age_service.set_age(head, years)
        bpy.context.view_layer.update()
        values = _key_values(head)
        values["mix"] = _mix_factor(head)
        expected = age_service.expected_values(head, years)
        for entry in schedule:
            got = values["mix"] if entry["kind"] == "material" else values[entry["name"]]
            assert abs(got - expected[entry["name"]]) < 1e-5, (entry["name"], years)  # Blender drops ~1e-6
        if previous is not None:  # depth grows: every key but the young-width ones, which hand over
            assert all(values[k] >= previous[k] - 1e-9 for k in values if k not in narrow)
        previous = values
    # all at full depth and at the old width by 90
    assert all(v == pytest.approx(0.0 if k in narrow else 1.0) for k, v in previous.items())


def test_keyframed_age_equals_direct_age(fresh_blend, head):
    from headaging_addon.blender.services import age as age_service

    bpy = fresh_blend
    scene = bpy.context.scene
    ages = {1: 30.0, 5: 52.5, 9: 71.0, 13: 88.0}
    for frame, years in ages.items():
        age_service.keyframe_age(head, frame, years)
    frames = sorted(ages) + [3, 11]  # keyed frames and interpolated ones
    animated = {}
    for frame in frames:
        scene.frame_set(frame)
        animated[frame] = (head.headaging_age.years, _evaluated_positions(bpy, head))
    head.animation_data_clear()
    distinct = set()
    for frame in frames:
        years, positions = animated[frame]
        age_service.set_age(head, years)
        direct = _evaluated_positions(bpy, head)
        assert np.abs(direct - positions).max() < 1e-6, frame
        distinct.add(round(years, 3))
    assert len(distinct) == len(frames)
    young, old = animated[1][1], animated[13][1]
    assert np.abs(young - old).max() > 1e-4  # the animation does change the mesh


def test_age_changes_only_key_values_and_mix(fresh_blend, head):
    from headaging_addon.blender.services import age as age_service

    bpy = fresh_blend
    keys = head.data.shape_keys.key_blocks
    count, basis = len(head.data.vertices), _positions(head.data).copy()
    basis_key = np.empty(count * 3, dtype=np.float32)
    keys[0].data.foreach_get("co", basis_key)
    names = [k.name for k in keys]
    before = (_key_values(head), _mix_factor(head))
    age_service.set_age(head, 77)
    bpy.context.view_layer.update()
    after = (_key_values(head), _mix_factor(head))
    assert after != before
    assert len(head.data.vertices) == count
    assert np.array_equal(_positions(head.data), basis)
    check = np.empty_like(basis_key)
    head.data.shape_keys.key_blocks[0].data.foreach_get("co", check)
    assert np.array_equal(check, basis_key)
    assert [k.name for k in head.data.shape_keys.key_blocks] == names


def test_skin_mix_follows_age(fresh_blend, head, prepared):
    from headaging_addon.blender.services import age as age_service

    bpy = fresh_blend
    report = prepared[1]
    assert "skipped" not in report["skin"]
    assert head.active_material.node_tree.nodes.get(MIX_NODE) is not None
    factors = []
    for years in (25, 50, 90):
        age_service.set_age(head, years)
        bpy.context.view_layer.update()
        factors.append(_mix_factor(head))
    assert factors[0] == pytest.approx(0.0, abs=1e-6)
    assert factors[1] == pytest.approx((50 - 25) / (90 - 25), abs=1e-6)
    assert factors[2] == pytest.approx(1.0, abs=1e-6)


def test_no_skin_reference_is_reported_and_missing_landmark_skips_preset(fresh_blend):
    from headaging_addon.blender.services import age as age_service
    from headaging_addon.blender.services import shape as shape_service

    head = _open(fresh_blend, SAMPLE)
    shape_service.load_hm08_landmarks(head)
    shape_service.remove_landmarks(head, ["tr"])
    report = age_service.prepare_age(head, presets=("forehead", "crows_feet"))
    assert "no skin reference" in report["skin"]["skipped"]
    assert "tr" in report["presets_skipped"]["forehead"]
    assert "crows_feet" not in report["presets_skipped"]
    assert {w["preset"] for w in report["wrinkles"]} == {"crows_feet"}
    assert not any(e["kind"] == "material" for e in _schedule(head))
    # the same findings in the one warnings channel, one line each
    assert "wrinkle preset forehead skipped: missing landmarks: tr" in report["warnings"]
    assert "skin aging skipped: no skin reference image given" in report["warnings"]
    assert not any("crows_feet" in w for w in report["warnings"])
    assert all(isinstance(w, str) and "\n" not in w for w in report["warnings"])


def test_age_head_operator_shows_each_warning(fresh_blend, capfd):
    """A head without the trichion: Age Head skips the forehead preset and, with no skin
    reference, the skin; the operator reports each finding as a warning and still finishes."""
    from headaging_addon.blender.services import shape as shape_service

    bpy = fresh_blend
    head = _open(bpy, SAMPLE)
    bpy.context.view_layer.objects.active = head
    shape_service.load_hm08_landmarks(head)
    shape_service.remove_landmarks(head, ["tr"])
    capfd.readouterr()
    assert bpy.ops.headaging.age_head() == {"FINISHED"}
    out = capfd.readouterr().out.splitlines()
    assert "Warning: wrinkle preset forehead skipped: missing landmarks: tr" in out
    assert "Warning: skin aging skipped: no skin reference image given" in out
    assert head.headaging_age.schedule  # warnings are not failures


def test_age_out_of_range(fresh_blend, head):
    from headaging_addon.blender.services import age as age_service
    from headaging_addon.core.errors import HeadagingError

    for bad in (19.0, 90.5, 150.0):
        with pytest.raises(HeadagingError, match="between 20 and 90"):
            age_service.set_age(head, bad)
    fresh = _open(fresh_blend, SAMPLE)
    with pytest.raises(HeadagingError, match="between 20 and 90"):
        age_service.prepare_age(fresh, base_age=10)
    assert fresh.data.shape_keys is None


def test_head_without_landmarks_not_hm08(fresh_blend):
    from headaging_addon.blender.services import age as age_service
    from headaging_addon.core.errors import HeadagingError

    bpy = fresh_blend
    bpy.ops.mesh.primitive_uv_sphere_add()
    sphere = bpy.context.active_object
    with pytest.raises(HeadagingError) as info:
        age_service.prepare_age(sphere, presets=PRESETS)
    message = str(info.value)
    assert "landmark" in message.lower() or str(len(sphere.data.vertices)) in message
    assert sphere.data.shape_keys is None and not sphere.headaging_age.schedule


def test_failed_prepare_leaves_mesh_unchanged(fresh_blend):
    from headaging_addon.blender.services import age as age_service
    from headaging_addon.core.errors import HeadagingError

    head = _open(fresh_blend, SAMPLE)
    head.shape_key_add(name="Basis")
    head.shape_key_add(name="Wrinkles")  # headaging's own key, left by hand: Age Head refuses
    before = _positions(head.data).tobytes()
    count = len(head.data.vertices)
    with pytest.raises(HeadagingError, match="already has headaging shape keys"):
        age_service.prepare_age(head, presets=PRESETS)
    assert len(head.data.vertices) == count
    assert _positions(head.data).tobytes() == before
    assert [k.name for k in head.data.shape_keys.key_blocks] == ["Basis", "Wrinkles"]
    assert not head.headaging_age.schedule and len(head.headaging_wrinkles.items) == 0


def test_the_users_own_shape_keys_are_kept(fresh_blend):
    from headaging_addon.blender.services import age as age_service

    head = _open(fresh_blend, SAMPLE)
    head.shape_key_add(name="Basis")
    smile = head.shape_key_add(name="Smile")
    smile.value = 0.25
    age_service.prepare_age(head, presets=PRESETS)
    names = [k.name for k in head.data.shape_keys.key_blocks]
    assert names[:2] == ["Basis", "Smile"] and head.data.shape_keys.key_blocks["Smile"].value == 0.25
    age_service.clear_age(head)
    assert [k.name for k in head.data.shape_keys.key_blocks] == ["Basis", "Smile"]


def test_drivers_survive_save_and_reload(fresh_blend, head, tmp_path):
    from headaging_addon.blender.services import age as age_service

    bpy = fresh_blend
    path = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    head = _open(bpy, path)
    for years in (33, 66, 85):
        age_service.set_age(head, years)
        bpy.context.view_layer.update()
        expected = age_service.expected_values(head, years)
        values = _key_values(head)
        for name, value in values.items():
            assert value == pytest.approx(expected[name], abs=1e-6)
        assert any(v > 0 for v in values.values())


def test_clear_age_restores_original(fresh_blend, head, prepared):
    from headaging_addon.blender.services import age as age_service

    original = prepared[2]
    assert len(head.data.vertices) > len(original)  # prepare refined the mesh
    age_service.clear_age(head)
    assert len(head.data.vertices) == len(original)
    assert np.array_equal(_positions(head.data), original)
    assert head.data.shape_keys is None
    assert not head.headaging_age.schedule
    assert not any(i.group.startswith("preset ") for i in head.headaging_wrinkles.items)
    mat = head.active_material
    tree_anim = mat.node_tree.animation_data
    assert tree_anim is None or len(tree_anim.drivers) == 0


def test_operators(fresh_blend):
    bpy = fresh_blend
    head = _open(bpy, SAMPLE)
    count = len(head.data.vertices)
    bpy.context.view_layer.objects.active = head
    head.headaging_age.base_age = 30
    assert bpy.ops.headaging.age_head() == {"FINISHED"}
    assert head.headaging_age.schedule and head.data.shape_keys is not None
    assert head.headaging_age.years == pytest.approx(30)
    assert bpy.ops.headaging.clear_age() == {"FINISHED"}
    assert head.data.shape_keys is None and len(head.data.vertices) == count


def test_age_lives_in_a_custom_property_with_a_proxy(fresh_blend, head):
    """``obj["headaging_age_years"]`` is the stored age (UI range, description, overridable);
    ``headaging_age.years`` reads and writes it and cannot be keyframed (keyframes go on the property)."""
    from headaging_addon.blender.services import age as age_service

    bpy = fresh_blend
    key = "headaging_age_years"
    ui = head.id_properties_ui(key).as_dict()
    assert (ui["min"], ui["max"], ui["soft_min"], ui["soft_max"]) == (20.0, 90.0, 20.0, 90.0)
    assert "years" in ui["description"]
    assert head.is_property_overridable_library(f'["{key}"]')
    head.headaging_age.years = 64.0
    assert head[key] == 64.0 and age_service.get_age(head) == 64.0
    bpy.context.view_layer.update()
    shape_key = next(e["name"] for e in _schedule(head) if "preset" not in e and e["kind"] == "shape_key")
    assert head.data.shape_keys.key_blocks[shape_key].value == pytest.approx((64 - 25) / 65, abs=1e-6)
    age_service.set_age(head, 33.0)
    assert head.headaging_age.years == 33.0
    assert head.id_properties_ui(key).as_dict()["max"] == 90.0  # assignment keeps the UI data
    with pytest.raises(TypeError, match="not animatable"):
        head.keyframe_insert("headaging_age.years", frame=1)


def test_keyframe_age_operator_keys_the_custom_property(fresh_blend, head):
    from bpy_extras import anim_utils

    bpy = fresh_blend
    bpy.context.view_layer.objects.active = head
    scene = bpy.context.scene
    for frame, years in ((1, 35.0), (20, 80.0)):
        scene.frame_set(frame)
        head.headaging_age.years = years
        assert bpy.ops.headaging.keyframe_age() == {"FINISHED"}
    anim = head.animation_data
    fcurves = anim_utils.action_get_channelbag_for_slot(anim.action, anim.action_slot).fcurves
    assert [f.data_path for f in fcurves] == ['["headaging_age_years"]']
    assert [tuple(k.co) for k in fcurves[0].keyframe_points] == [(1.0, 35.0), (20.0, 80.0)]
    scene.frame_set(20)
    assert head["headaging_age_years"] == pytest.approx(80.0)


def _crease_profile(bpy, head, line_name, years):
    """Across the middle of the wrinkle ``line_name``: ``(crest height, crest distance, outer
    half-height distance)`` in object units, measured on the evaluated mesh at ``years`` (the
    anthropometric shape key's own motion taken out), distances straight to the line's path."""
    from headaging_addon.blender.io import mesh as meshio
    from headaging_addon.blender.services import age as age_service
    from headaging_addon.blender.services import wrinkles as ws
    from headaging_addon.core.surface import prepare_surface
    from headaging_addon.core.wrinkles import erosion
    from headaging_addon.core.wrinkles.path import wrinkle_path

    src = ws.source_mesh(head)
    surface = prepare_surface(meshio.get_positions(src), *meshio.get_faces(src))
    item = head.headaging_wrinkles.items[line_name]
    path = wrinkle_path(surface, None, [p.vertex for p in item.points], tolerance=item.width, name=line_name)
    keys = head.data.shape_keys.key_blocks
    basis = np.array([k.co for k in keys[0].data])
    shape = next(k for k in keys if k.name.startswith("Age "))
    shape_delta = np.array([k.co for k in shape.data]) - basis
    age_service.set_age(head, years)
    moved = _evaluated_positions(bpy, head) - basis - shape.value * shape_delta
    dist, _, arc, _ = erosion.Polyline(path.points).closest(basis)
    middle = (arc > 0.35 * path.length) & (arc < 0.65 * path.length) & (dist < 2.5 * item.width)
    bins = np.linspace(0.0, 2.5 * item.width, 51)
    which = np.digitize(dist[middle], bins) - 1
    height = np.linalg.norm(moved[middle], axis=1)
    filled = np.bincount(which, minlength=50)[:50] > 0  # the aligned cut leaves bins between rows empty
    profile = np.array([height[which == i].max() for i in np.flatnonzero(filled)])
    centre = (0.5 * (bins[1:] + bins[:-1]))[filled]
    k = int(profile.argmax())
    j = k + int(np.flatnonzero(profile[k:] < 0.5 * profile[k])[0])  # first sample below half depth
    # the mesh is linear between two samples: where it falls to half depth
    u = (profile[j - 1] - 0.5 * profile[k]) / (profile[j - 1] - profile[j])
    return profile[k], centre[k], centre[j - 1] + u * (centre[j] - centre[j - 1])


def test_crease_widens_with_age_and_deepens_on_schedule(fresh_blend, head, prepared):
    """Measured on the evaluated mesh across the middle of a forehead line: at 85 the crease is
    wider than at 50 (its crest and its outer half-depth lie farther from the line), and its depth
    is the schedule's depth fraction times the line's depth at both ages."""
    from headaging_addon.core.wrinkles.presets import depth_fraction

    row = next(w for w in prepared[1]["wrinkles"] if w["preset"] == "forehead")
    assert row["width_old"] > row["width"] and row["shape_key_wide"] in head.data.shape_keys.key_blocks
    items = head.headaging_wrinkles.items
    assert {w.name: w.old_width_of for w in items if w.old_width_of} == {
        r["name"] + " wide": r["name"] for r in prepared[1]["wrinkles"] if "shape_key_wide" in r
    }  # Age Head marks each line's old-width entry
    measured = {}
    for years in (50.0, 85.0):
        crest, at, half = _crease_profile(fresh_blend, head, row["name"], years)
        s = depth_fraction(years, row["onset_age"], row["full_age"])
        assert s > 0 and crest == pytest.approx(s * row["depth"], rel=0.03), years
        measured[years] = (at, half)
    (at50, half50), (at85, half85) = measured[50.0], measured[85.0]
    assert half85 > 1.15 * half50 and at85 > at50
    # at full depth the crease has the old width: the profile is at half its crest at 0.594 width
    assert half85 == pytest.approx(0.594 * row["width_old"], abs=1.5 * 2.5 * row["width"] / 50)
    print(
        f"crease at 50 / 85 years: crest at {at50:.5f} / {at85:.5f}, half depth at {half50:.5f} / {half85:.5f}"
    )


def test_heads_prepared_by_earlier_versions_keep_ageing(fresh_blend, head):
    """A head with one ramped key per line and a schedule without width blends (as earlier versions
    wrote them): set_age, expected_values and clear_age still work."""
    from headaging_addon.blender.services import age as age_service

    bpy = fresh_blend
    schedule = _schedule(head)
    keys = head.data.shape_keys.key_blocks
    earlier = []
    for entry in schedule:
        blend = entry.pop("blend", None)
        entry.pop("dip", None)
        if blend == "wide":
            keys[entry["name"]].driver_remove("value")
            head.shape_key_remove(keys[entry["name"]])
            continue
        if blend == "narrow":
            text = age_service.driver_expression(entry["onset"], entry["full"])
            keys[entry["name"]].driver_add("value").driver.expression = text
        earlier.append(entry)
    head.headaging_age.schedule = json.dumps(earlier)
    for years in (40.0, 70.0):
        age_service.set_age(head, years)
        bpy.context.view_layer.update()
        want = age_service.expected_values(head, years)
        for e in earlier:
            if e["kind"] == "shape_key":
                ramp = min(1.0, max(0.0, (years - e["onset"]) / (e["full"] - e["onset"])))
                assert want[e["name"]] == pytest.approx(ramp)
                assert keys[e["name"]].value == pytest.approx(ramp, abs=1e-6), (e["name"], years)
    age_service.clear_age(head)
    assert head.data.shape_keys is None and not head.headaging_age.schedule
    assert not any(i.group.startswith("preset ") for i in head.headaging_wrinkles.items)
