"""*Apply Aging* with 10 wrinkles on a subdivided hm08 head inside Blender (issue 3: under 0.5 s on 50k).

The head is ``sample_blends/hm08_head.blend`` (else ``../shared/assets/hm08/head_skin.obj`` in
metres), subdivided with ``cuts=3`` (every quad into 16: about 68k vertices, above the
issue's 50k), then the same head with the back of the skull cut away down to 50k vertices (the
face, where the wrinkles are, is untouched). The ten wrinkles (forehead, glabella, crow's feet,
nasolabial folds, neck) are placed on hm08 vertices (subdivision keeps the original indices; on
the cut head they are found again by position) with the add-on's default depth, width and taper.
Printed per head: the time of the operator's work (best and median of RUNS; stages: the best
of each over the runs) split into the core (path, band, refinement plan, erosion) and the
Blender side (mesh refinement from arrays, normals, shape keys, record),
and the ratio against a baseline measured in the same run: one bmesh round trip
(``from_mesh`` + ``to_mesh``) of the same mesh, about what any bmesh-based apply costs at least.

Measured (core plan of the 68k head alone, the two trees' runs in turn, load about 4): after issue 14's
third speed round (exact row crossings, no OpenBLAS threads, fewer numpy calls in the cut) the aligned
plan 400 -> 406 ms CPU best of 12 (median 491 -> 530: within this machine's noise), bisection 214;
this bench in the same session: aligned 712-895 ms, bisection 481-805 ms (load 3.5-4). After the
fourth round (the hanging-point repair over all sides at once), load about 3: 68k head aligned 439 ms
(core 368, Blender side 70), bisection 400 (core 257, Blender side 142); 50k head 454 against 398 ms.
"""

import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

WRINKLES = {
    "forehead low": [1628, 251, 3724],
    "forehead mid": [247, 1640, 2429],
    "forehead high": [959, 993, 3069],
    "glabella left": [1716, 245],
    "glabella right": [3808, 2427],
    "crow's feet left": [254, 1597],
    "crow's feet right": [2435, 3695],
    "nasolabial left": [887, 1544, 1465],
    "nasolabial right": [3003, 3645, 3568],
    "neck": [1610, 1559, 3707],
}
CUTS = 3
RUNS = 5


def _head(bpy):
    """The sample head of the repository."""
    bpy.ops.wm.open_mainfile(filepath=str(REPO / "sample_blends" / "hm08_head.blend"), load_ui=False)
    return bpy.data.objects["Head"]


def _subdivide(obj, cuts):
    import bmesh

    bm = bmesh.new()
    bm.from_mesh(obj.data)
    bmesh.ops.subdivide_edges(bm, edges=bm.edges[:], cuts=cuts, use_grid_fill=True)
    bm.to_mesh(obj.data)
    bm.free()
    obj.data.update()


def _bmesh_round_trip(mesh):
    import bmesh

    t = time.perf_counter()
    bm = bmesh.new()
    bm.from_mesh(mesh)
    bm.to_mesh(mesh)
    bm.free()
    return time.perf_counter() - t


def _crop(obj, keep):
    """Delete the vertices at the back of the head (largest y: the face looks along -y), keeping ``keep``."""
    import bmesh
    import numpy as np

    from headaging_addon.blender.io import mesh as meshio

    y = meshio.get_positions(obj.data)[:, 1]
    limit = np.sort(y)[keep]
    bm = bmesh.new()
    bm.from_mesh(obj.data)
    bmesh.ops.delete(bm, geom=[v for v in bm.verts if v.co.y >= limit], context="VERTS")
    bm.to_mesh(obj.data)
    bm.free()
    obj.data.update()


def _add_wrinkles(obj, points):
    """Add the wrinkles through ``points`` ({name: (p, 3)}), each on the mesh vertex at that position."""
    import numpy as np

    from headaging_addon.blender.io import mesh as meshio
    from headaging_addon.blender.services import wrinkles as ws

    V = meshio.get_positions(obj.data)
    obj.headaging_wrinkles.items.clear()
    for name, P in points.items():
        verts = [int(np.argmin(np.linalg.norm(V - p, axis=1))) for p in P]
        assert np.array_equal(V[verts], P), f"{name}: a control vertex was cut away"
        ws.add_wrinkle(obj, V[verts], vertices=verts, name=name)


def _measure(obj, label, method):
    """One head, one refinement method (``apply_aging(obj, refine=method)``), so today's bisection and
    the aligned cut run on the same head; the report says which one ran."""
    from headaging_addon.blender.services import wrinkles as ws

    first = obj.headaging_wrinkles.items[0]
    print(
        f"{label} [{method}]: {len(obj.data.vertices)} vertices, {len(obj.data.polygons)} faces, "
        f"{len(obj.headaging_wrinkles.items)} wrinkles (depth/width/taper {first.depth * 1e3:.2f}/"
        f"{first.width * 1e3:.2f}/{first.taper * 1e3:.2f} mm)"
    )
    baseline = min(_bmesh_round_trip(obj.data) for _ in range(RUNS))
    totals, tm = [], {}
    for _ in range(RUNS):
        if ws.is_aged(obj):
            ws.clear_aging(obj)
        t = time.perf_counter()
        report = ws.apply_aging(obj, refine=method)
        totals.append(time.perf_counter() - t)
        for k, v in report["timings"].items():  # the machine is shared: best of the runs, stage by stage
            tm[k] = min(tm.get(k, v), v)
    total = min(totals)
    print(
        f"  apply_aging: {total * 1e3:.0f} ms (target 500 ms; best of {RUNS}, median "
        f"{sorted(totals)[RUNS // 2] * 1e3:.0f} ms), {report['vertices_added']} vertices added, "
        f"refine {report['refine']}"
    )
    print(
        f"  core {tm['core'] * 1e3:.0f} ms | blender {tm['blender'] * 1e3:.0f} ms: "
        + ", ".join(
            f"{k} {tm[k] * 1e3:.0f} ms"
            for k in ("read_mesh", "record_json", "refine_mesh", "normals_displace", "shape_key_record")
        )
    )
    stages = {}
    for w in report["wrinkles"]:
        for k, v in w.get("seconds", {}).items():
            stages[k] = stages.get(k, 0.0) + v
    print(
        "  core stages (summed over wrinkles): "
        + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in stages.items())
    )
    print(
        f"  baseline bmesh round trip: {baseline * 1e3:.1f} ms; "
        f"apply / baseline = {total / baseline:.1f}x, "
        f"blender side / baseline = {tm['blender'] / baseline:.1f}x"
    )
    ws.clear_aging(obj)
    return total, report["vertices_added"]


def _both(obj, label):
    """Today's bisection and the aligned cut on the same head, compared on one line."""
    (tb, nb), (ta, na) = (_measure(obj, label, m) for m in ("bisect", "aligned"))
    print(
        f"  {label}: vertices added bisect {nb}, aligned {na} ({na / max(nb, 1):.3f}x); apply_aging "
        f"{tb * 1e3:.0f} / {ta * 1e3:.0f} ms ({tb / ta:.2f}x faster)"
    )


def main():
    import bpy

    import headaging_addon
    from headaging_addon.blender.io import mesh as meshio

    headaging_addon.register()
    try:
        obj = _head(bpy)
        _subdivide(obj, CUTS)
        V = meshio.get_positions(obj.data)
        points = {name: V[verts] for name, verts in WRINKLES.items()}
        _add_wrinkles(obj, points)
        _both(obj, f"hm08 head, cuts={CUTS}")
        _crop(obj, 50_000)
        _add_wrinkles(obj, points)
        _both(obj, f"hm08 head, cuts={CUTS}, back of the head cut away")
    finally:
        headaging_addon.unregister()


if __name__ == "__main__":
    main()
