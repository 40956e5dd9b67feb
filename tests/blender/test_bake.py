"""``headaging bake`` and the maps against the geometry, on the real hm08 head in real Blender.

Agreement: two preset lines applied as geometry (refined and displaced by the wrinkle service)
and baked as maps at 4096 x 4096; the height map sampled (bilinear) at the refined mesh's vertex
UVs gives each vertex's displacement, and the normal map decoded in Blender's tangent frame gives
the displaced mesh's normals. About 3 s for the bake on this machine.
"""

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from headaging_addon import cli
from headaging_addon.core.maps import files

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_blends" / "hm08_head.blend"
LINES = ("forehead 2", "nasolabial L")


def _head(bpy):
    bpy.ops.wm.open_mainfile(filepath=str(SAMPLE))
    return bpy.data.objects["Head"]


def _preset_lines(head, names=LINES):
    from headaging_addon.blender.io import mesh as meshio
    from headaging_addon.core import landmarks as lm
    from headaging_addon.core.wrinkles import presets as wp

    V = meshio.get_positions(head.data)
    found, _ = wp.preset_wrinkles(V, meshio.get_normals(head.data), lm.load_hm08_defaults(), "female")
    return [w for w in found if w.name in names], V


def bilinear(H, uv):
    """Bilinear sample of a tile image ``H`` (s, s), row 0 at the top, at UVs (q, 2)."""
    s = H.shape[0]
    x, y = uv[:, 0] * s - 0.5, (1.0 - uv[:, 1]) * s - 0.5
    x0 = np.clip(np.floor(x).astype(np.int64), 0, s - 2)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, s - 2)
    fx, fy = np.clip(x - x0, 0, 1), np.clip(y - y0, 0, 1)
    return (
        H[y0, x0] * (1 - fx) * (1 - fy)
        + H[y0, x0 + 1] * fx * (1 - fy)
        + H[y0 + 1, x0] * (1 - fx) * fy
        + H[y0 + 1, x0 + 1] * fx * fy
    )


def test_maps_give_the_refined_vertices_their_displacement_and_normals(fresh_blend):
    from headaging_addon.blender.services import maps as ms
    from headaging_addon.blender.services import wrinkles as ws

    bpy = fresh_blend
    head = _head(bpy)
    lines, V = _preset_lines(head)
    assert len(lines) == 2
    for w in lines:
        ws.add_wrinkle(
            head, V[w.vertices], vertices=w.vertices, name=w.name, depth=w.depth, width=w.width, taper=w.taper
        )
    maps, uv_name = ms.bake_object(head, [w.spec_dict() for w in lines], size=4096, margin=4)
    ws.apply_aging(head)
    me = head.data
    n, k = len(me.vertices), len(me.loops)
    assert n > 4280  # refined
    erosion = np.empty(n, np.float32)
    me.attributes[ws.EROSION_ATTR].data.foreach_get("value", erosion)
    uv = np.empty(k * 2, np.float32)
    me.uv_layers[uv_name].uv.foreach_get("vector", uv)
    corner_vert = np.empty(k, np.int32)
    me.loops.foreach_get("vertex_index", corner_vert)
    first = np.full(n, -1)
    first[corner_vert[::-1]] = np.arange(k)[::-1]  # each vertex's first corner
    sampled = bilinear(
        maps.tiles[1001].height.astype(np.float64), uv.reshape(-1, 2)[first].astype(np.float64)
    )
    depth = max(w.depth for w in lines)
    where = (erosion > 0) | (sampled > 0)
    assert where.sum() > 1000
    err = np.abs(sampled[where] - erosion[where]) / depth
    assert np.median(err) < 0.02
    assert np.percentile(err, 90) < 0.10
    # the two lines are both there, at their depths
    assert np.max(sampled) == pytest.approx(np.max(erosion), rel=0.05)

    # the normal map, decoded as Blender's Normal Map node does with the undisplaced refined
    # mesh's own MikkTSpace frame, gives the displaced mesh's normals (Blender's corner normals)
    from headaging_addon.blender.io import maps as mapio
    from headaging_addon.core.maps import normal

    uv_c, T, S, N0 = mapio.corner_frames(me, uv_name)
    bpy.context.view_layer.update()
    aged = head.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    N1 = np.empty(k * 3, np.float32)
    aged.corner_normals.foreach_get("vector", N1)
    N1 = N1.reshape(-1, 3).astype(np.float64)
    colour = np.stack(
        [bilinear(maps.tiles[1001].normal[..., i].astype(np.float64), uv_c) for i in range(3)], 1
    )
    decoded = normal.decode(colour, T, S, N0)
    moved = erosion[corner_vert] > 0.05 * depth

    def angle(a, b):
        cos = np.einsum("ij,ij->i", a, b) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))

    tilt, miss = angle(N0[moved], N1[moved]), angle(decoded[moved], N1[moved])
    assert moved.sum() > 2000 and np.median(tilt) > 5.0  # the wrinkles do turn the normals
    assert np.median(miss) < 0.15 * np.median(tilt)
    assert np.percentile(miss, 90) < 0.5 * np.percentile(tilt, 90)


def _spec(tmp_path, bpy):
    head = _head(bpy)
    lines, V = _preset_lines(head, ("forehead 2",))
    path = tmp_path / "spec.json"
    path.write_text(json.dumps({"wrinkles": [lines[0].spec_dict()]}))
    return path


def _exr_channels(path):
    data = Path(path).read_bytes()
    at = data.index(b"chlist\0") + len(b"chlist\0")
    (size,) = struct.unpack("<i", data[at : at + 4])
    block, names = data[at + 4 : at + 4 + size], []
    while block[0]:
        end = block.index(b"\0")
        names.append(block[:end].decode())
        pixel_type = struct.unpack("<i", block[end + 1 : end + 5])[0]
        assert pixel_type == 2  # FLOAT: 32 bits
        block = block[end + 17 :]
    return names


def test_bake_command_writes_exr_maps_and_report(fresh_blend, tmp_path):
    spec = _spec(tmp_path, fresh_blend)
    out, report_path = tmp_path / "maps", tmp_path / "report.json"
    code = cli.main(
        [
            "bake",
            str(SAMPLE),
            "-o",
            str(out),
            "--spec",
            str(spec),
            "--size",
            "512",
            "--report",
            str(report_path),
            "--quiet",
        ]
    )
    assert code == 0
    report = json.loads(report_path.read_text())
    assert report["ok"] and report["tiles"] == [1001] and report["uv_map"] == "UVMap"
    maps = report["maps"]
    assert maps["height"] == str(out / "height.exr") and maps["normal"] == str(out / "normal.exr")
    assert maps["masks"] == {}
    assert sorted(p.name for p in out.iterdir()) == ["height.exr", "normal.exr"]  # no temporary left
    assert _exr_channels(maps["height"]) == ["Y"]
    assert _exr_channels(maps["normal"]) == ["B", "G", "R"]
    h, _ = files.read_exr(Path(maps["height"]).read_bytes())
    nrm, _ = files.read_exr(Path(maps["normal"]).read_bytes())
    assert h.shape == (512, 512, 1) and nrm.shape == (512, 512, 3)
    assert 0.7 * 0.00045 < h.max() < 1.3 * 0.00045
    assert (nrm[h[..., 0] == 0] == np.float32([0.5, 0.5, 1.0])).all(axis=1).mean() > 0.99


def test_bake_years_png16_directx_masks(fresh_blend, tmp_path):
    out, report_path = tmp_path / "maps", tmp_path / "report.json"
    args = ["bake", str(SAMPLE), "-o", str(out), "--years", "60", "--sex", "male", "--size", "256"]
    code = cli.main(args + ["--format", "png16", "--directx", "--report", str(report_path), "--quiet"])
    assert code == 0
    report = json.loads(report_path.read_text())
    masks = report["maps"]["masks"]
    assert set(masks) == {
        "forehead",
        "glabellar",
        "crows_feet",
        "under_eye",
        "nasolabial",
        "marionette",
        "upper_lip",
        "neck",
    }
    assert all(Path(p).is_file() and p.endswith(".png") for p in masks.values())
    assert report["regions"]["forehead"]["weight"] == pytest.approx(
        (60 - report["regions"]["forehead"]["onset_age"]) / (75 - report["regions"]["forehead"]["onset_age"]),
        abs=1e-3,
    )
    enc = report["encoding"]["height"]
    assert enc["offset"] == 0.0 and 0.0003 < enc["scale"] < 0.002
    head = Path(report["maps"]["height"]).read_bytes()[:26]
    assert head[24] == 16 and head[25] == 0  # 16-bit grey
    assert Path(report["maps"]["normal"]).read_bytes()[24:26] == bytes([16, 2])  # 16-bit RGB
    # the same bake in the OpenGL convention: only green differs, flipped
    gl = tmp_path / "gl"
    assert cli.main(args[:3] + [str(gl)] + args[4:] + ["--format", "png16", "--quiet"]) == 0
    from headaging_addon.blender.io import image as imageio

    a, _ = imageio.read_image(report["maps"]["normal"])
    b, _ = imageio.read_image(str(gl / "normal.png"))
    assert np.array_equal(a[..., [0, 2]], b[..., [0, 2]])
    assert np.abs(a[..., 1] - (1.0 - b[..., 1])).max() < 2.0 / 65535
    assert np.abs(b[..., 1] - 0.5).max() > 0.05


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--spec", "missing.json"], "spec file not found"),
        (["--years", "120", "--sex", "male"], "age must be between"),
        (["--years", "60"], "needs --sex"),
        (["--years", "60", "--sex", "male", "--uv", "Nope"], "no UV map 'Nope'"),
    ],
)
def test_bake_bad_input_exit_1_and_nothing_written(fresh_blend, tmp_path, capsys, extra, words):
    out = tmp_path / "maps"
    code = cli.main(["bake", str(SAMPLE), "-o", str(out), "--size", "64", *extra])
    err = capsys.readouterr().err.strip()
    assert code == 1 and words in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_bake_bad_arguments_exit_2(tmp_path, capsys):
    for extra in (["--size", "3"], ["--format", "png8"], ["--margin", "x"], []):
        with pytest.raises(SystemExit) as info:
            cli.main(
                ["bake", str(SAMPLE), "-o", str(tmp_path / "m"), "--years", "60", "--sex", "male", *extra][
                    : None if extra else 4
                ]
            )
        assert info.value.code == 2


def test_udim_head_gives_one_file_per_tile_and_a_tiled_image(fresh_blend, tmp_path):
    from headaging_addon.blender.services import maps as ms

    bpy = fresh_blend
    spec = _spec(tmp_path, bpy)
    head = _head(bpy)
    layer = head.data.uv_layers.active
    uv = np.empty(len(head.data.loops) * 2, np.float32)
    layer.uv.foreach_get("vector", uv)
    uv = uv.reshape(-1, 2)
    faces = np.repeat(np.arange(len(head.data.polygons)), 4)
    centre_u = np.bincount(faces, uv[:, 0]) / 4
    uv[centre_u[faces] > 0.5, 0] += 0.5  # the right half of the layout (the face) into tile 1002
    layer.uv.foreach_set("vector", uv.ravel())
    blend = tmp_path / "udim.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    out, report_path = tmp_path / "maps", tmp_path / "r.json"
    args = ["bake", str(blend), "-o", str(out), "--spec", str(spec), "--size", "256", "--margin", "2"]
    assert cli.main(args + ["--report", str(report_path), "--quiet"]) == 0
    report = json.loads(report_path.read_text())
    assert report["tiles"] == [1001, 1002]
    assert report["maps"]["height"] == str(out / "height.<UDIM>.exr")
    assert sorted(p.name for p in out.iterdir()) == [
        "height.1001.exr",
        "height.1002.exr",
        "normal.1001.exr",
        "normal.1002.exr",
    ]
    h1 = files.read_exr((out / "height.1001.exr").read_bytes())[0]
    h2 = files.read_exr((out / "height.1002.exr").read_bytes())[0]
    assert not h1.any() and h2.max() > 0.0003  # the forehead line lies in tile 1002
    # in Blender the maps come in as tiled (UDIM) images
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    head = bpy.data.objects["Head"]
    from headaging_addon.blender.services import wrinkles as ws

    entries = ws.parse_spec(json.loads(spec.read_text()))
    ws.set_wrinkles_from_spec(head, entries)
    report = ms.apply_maps(head, size=256, pack=True)
    img = bpy.data.images[report["images"][0]]
    assert report["tiles"] == [1001, 1002]
    assert img.source == "TILED" and sorted(t.number for t in img.tiles) == [1001, 1002]
    ms.clear_maps(head)
    assert report["images"][0] not in bpy.data.images
