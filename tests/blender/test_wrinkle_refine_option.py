"""The refinement method as a product option (real bpy): ``wrinkle --refine aligned|bisect``, the
panel's ``refine`` property, the report naming the method that ran, the .blend keeping it, and
Transfer replaying an aligned plan exactly.

The hm08 OBJ files are in decimetres; the sample .blend head is in metres.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from headaging_addon import cli
from headaging_addon.blender.io import mesh as meshio
from headaging_addon.blender.services import wrinkles as ws
from headaging_addon.commands import wrinkle as wrinkle_cmd
from headaging_addon.core.errors import HeadagingError
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.wrinkles import plan as core_plan

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_blends" / "hm08_head.blend"
FOREHEAD = [1628, 251, 3724]


def test_command_constants_agree_with_the_core():
    # the command keeps its own copy so that --help does not import numpy
    assert wrinkle_cmd.METHODS == core_plan.METHODS
    assert wrinkle_cmd.DEFAULT_METHOD == core_plan.DEFAULT_METHOD


def _spec(tmp_path, skin):
    """A spec file with one forehead line of the hm08 OBJ (decimetres: 0.5 mm deep, 6 mm wide)."""
    line = dict(name="Forehead", points=read_obj(str(skin)).V[FOREHEAD].tolist(), depth=0.005, width=0.06)
    (tmp_path / "spec.json").write_text(json.dumps({"wrinkles": [dict(line, taper=0.1)]}))
    return tmp_path / "spec.json"


def test_refine_flag_runs_the_named_method(fresh_blend, hm08_dir, tmp_path):
    skin = hm08_dir / "head_skin.obj"
    spec = _spec(tmp_path, skin)
    n = len(read_obj(str(skin)).V)
    faces, added = {}, {}
    for method in core_plan.METHODS:
        out, rep = tmp_path / f"{method}.obj", tmp_path / f"{method}.json"
        args = ["wrinkle", str(skin), "-o", str(out), "--spec", str(spec), "--report", str(rep), "--quiet"]
        assert cli.main([*args, "--refine", method]) == 0
        report = json.loads(rep.read_text())
        assert report["refine"] == {"method": method}
        aged = read_obj(str(out))
        assert len(aged.V) == n + report["vertices_added"] and report["vertices_added"] > 0
        assert report["wrinkles"][0]["max_displacement"] == pytest.approx(0.005, rel=0.1)
        faces[method], added[method] = aged.face_verts, report["vertices_added"]
    assert not np.array_equal(faces["aligned"], faces["bisect"])  # two different refinements ran
    assert added["aligned"] < added["bisect"]  # the cut adds far fewer vertices on this head
    default_rep = tmp_path / "default.json"
    args = ["wrinkle", str(skin), "-o", str(tmp_path / "d.obj"), "--spec", str(spec), "--quiet"]
    assert cli.main([*args, "--report", str(default_rep)]) == 0
    assert json.loads(default_rep.read_text())["refine"] == {"method": core_plan.DEFAULT_METHOD}
    with pytest.raises(SystemExit) as exc:
        cli.main([*args, "--refine", "loop"])
    assert exc.value.code == 2


def test_blend_output_keeps_the_method(fresh_blend, hm08_dir, tmp_path):
    bpy = fresh_blend
    skin = hm08_dir / "head_skin.obj"
    out = tmp_path / "aged.blend"
    args = ["wrinkle", str(skin), "-o", str(out), "--spec", str(_spec(tmp_path, skin)), "--quiet"]
    assert cli.main([*args, "--refine", "aligned"]) == 0
    bpy.ops.wm.open_mainfile(filepath=str(out), load_ui=False)
    (obj,) = [o for o in bpy.data.objects if o.type == "MESH" and ws.is_aged(o)]
    assert obj.headaging_wrinkles.refine == "ALIGNED"


def test_panel_property_chooses_the_method_and_transfer_replays_it(fresh_blend):
    bpy = fresh_blend
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLE), load_ui=False)
    obj = bpy.data.objects["Head"]
    V = meshio.get_positions(obj.data)
    original = V.copy()
    ws.add_wrinkle(
        obj, V[FOREHEAD], vertices=FOREHEAD, name="Forehead", depth=0.0005, width=0.006, taper=0.01
    )
    assert obj.headaging_wrinkles.refine == core_plan.DEFAULT_METHOD.upper()
    with pytest.raises(HeadagingError, match="refine must be one of aligned, bisect"):
        ws.apply_aging(obj, refine="loop")
    assert not ws.is_aged(obj) and np.array_equal(meshio.get_positions(obj.data), original)

    counts = {}
    for method in ("BISECT", "ALIGNED"):
        obj.headaging_wrinkles.refine = method
        report = ws.apply_aging(obj)  # re-applying starts again from the stored original
        assert report["refine"] == {"method": method.lower()}
        counts[method] = len(obj.data.vertices) - len(original)
        assert counts[method] > 0
    assert counts["ALIGNED"] < counts["BISECT"]
    twin = bpy.data.objects.new("Twin", obj.headaging_wrinkles.original_mesh.copy())
    bpy.context.scene.collection.objects.link(twin)
    ws.transfer_aging(obj, [twin])  # a head of the same topology replays the aligned plan exactly
    (fv, fs), (tv, ts) = (meshio.get_faces(o.data) for o in (obj, twin))
    assert np.array_equal(tv, fv) and np.array_equal(ts, fs)
    assert np.array_equal(*(meshio.get_positions(o.data) for o in (twin, obj)))
    ws.clear_aging(obj)
    assert np.array_equal(meshio.get_positions(obj.data), original)


def test_age_head_refines_the_presets_by_the_chosen_method(fresh_blend):
    from headaging_addon.blender.services import age as age_service

    bpy = fresh_blend
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLE), load_ui=False)
    head = bpy.data.objects["Head"]
    n = len(head.data.vertices)
    with pytest.raises(HeadagingError, match="refine must be one of"):
        age_service.prepare_age(head, presets=("crows_feet",), refine="loop")
    assert len(head.data.vertices) == n and head.data.shape_keys is None  # refused before any change
    for method in ("bisect", "aligned"):
        report = age_service.prepare_age(head, presets=("crows_feet",), refine=method)
        ran = report["wrinkle_aging"]["refine"]
        assert report["refine"] == ran["method"]
        assert report["wrinkles"] and all(w["preset"] == "crows_feet" for w in report["wrinkles"])
        # the presets' bands overlap (young and old width of each line, the lines of one eye beside
        # each other): the cut is usable there, so it runs as asked (no fallback, no warning)
        assert ran == {"method": method}
        assert not any("aligned refinement refused" in w for w in report["warnings"])
        age_service.clear_age(head)
        assert len(head.data.vertices) == n
    head.headaging_wrinkles.refine = "ALIGNED"  # None: the Wrinkles panel's setting
    assert age_service.prepare_age(head, presets=("crows_feet",))["wrinkle_aging"]["refine"] == {
        "method": "aligned"
    }
