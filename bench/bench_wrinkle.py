"""One wrinkle on a 1M-vertex and on a 50k-vertex mesh with the same band (core only).

Meshes: wavy quad grids with the same 1-unit edge length (1001 x 1001 and 225 x 225 vertices);
the same wrinkle (60 units long, width 5, depth 0.4, resolution 2, so that the steep zone is
refined to edges of at most 0.5 and the shoulders to at most 1.25) in the middle of both, so the
band, the refinement and the factors are the same work on both. Reported:

- one-time preparation per mesh: ``prepare_surface`` (normals, vertex->face table from the
  refinement helper's ``prepare_refinement``, which it calls, and the k-d tree), per million
  vertices, with the share of ``prepare_refinement`` alone;
- one wrinkle: ``plan_wrinkle_aging`` (path, band, refinement plan, factors, fold check) plus
  the displacement of the vertices it moves (new vertices at ``vert_weights @ V``, moved along
  interpolated normals); best of 5 runs;
- a whole-mesh baseline in the same run: a full multi-source Dijkstra from the line's
  vertices over the whole mesh, the factors of every vertex, and displacing every vertex.

Targets (issue 3): one wrinkle <= 30 ms on 1M and <= 2x its 50k time; preparation < 0.5 s per
million vertices. Measured on the project's 2-core machine shared with other jobs (so wall and CPU
times vary by +-30 % between runs): at the start of the speed work 76-128 ms on 1M (6534 new
vertices; path 15, band 5, refine 39, factors 6, fold check 4 ms); after it about 50 ms (5077 new
vertices; path 15, band 4, refine 21, factors 3.5, fold check 3.5 ms), ratio 1M / 50k about 1; later
37-38 ms CPU (path 11.5, band 3.4, refine 12.2, factors 3.2, fold check 3.4 ms) and, after fewer and
cheaper numpy calls in the path, band, factors and fold check (bit-for-bit the same results), 31-33 ms
CPU on a busy machine in the same A/B run (path 10.0, band 2.7, refine 12.2, factors 2.6, fold check
1.8 ms; the rest is the patch, the combination and the displacement). A further round (bit-for-bit
the same paths, byte-identical plans; fewer numpy calls per projection pass and a centroid walk
before the exact one in the path, lookup tables instead of sorts and searches in the refinement)
brought it to 22.5-23.5 ms wall on a quiet machine (path 6, band 2.5, refine 8, factors 2.4, fold
check 1.9 ms), 1M / 50k ratio 0.96-1.01, whole-mesh baseline 47x slower. The per-call numpy
overhead now sets most of what is left: a tiny band still costs about 3 ms of refinement.

The line-aligned cut (``method="aligned"``, issue 14) is measured beside the bisection, the two
methods' runs taken in turn (7 each, best CPU). At the start of its speed work, on the busy machine:
50k 146-150 ms CPU against the bisection's 32-34 (4.4-4.6x), 1M 142 against 33; the forehead line
73 against 65 (the bisection adds 23644 vertices there, the cut 1442). After it (byte-identical
plans: flip rounds that only look at the pairs next to the last round's flips and keep the
triangles' angles, the line field's values kept for the band's vertices, each distinct fan
triangle measured once, the line's nearest points tracked through the root search, the densified
line reusing the smoothing's projection tables, fewer numpy calls in the cut across the line and
the corner weights): 50k 127-128 ms against 32 (3.9-4.0x), 1M 125 against 32 (3.8x), forehead 64
against 67 (the cut now the faster); the 10 wrinkles of the Apply Aging head (68k vertices, core
plan only) 460 against 253 ms (base 559). With the rows mirrored beyond the crest (3279 new vertices
on 50k) a second round (byte-identical plans: working polygons stored only as wide as the widest,
slabs compacted with one nonzero and bincounts instead of two argsorts, carrier sides compared by one
key per vertex and the carrier table's search arrays made once) took the aligned plan alone from
about 138 to 101 ms CPU on 50k and 137 to 98 on 1M (best runs, the two trees' runs taken in turn);
in this bench, busy machine, 1M 140 -> 122 ms CPU against the bisection's 36-39 (3.9x -> 3.2x),
forehead 73 -> 64 ms. A third round: the end-tangent dot products no longer go to OpenBLAS's threads
(4 threaded matrix-vector products per aligned plan, after which the worker spun on the second
core: CPU 2x wall at load 0.4), the row field's crossings solved exactly on the line's pieces (2
evaluations per crossing instead of 7; plans change: every crossing is now at its level to
rounding, where the regula falsi's 6 steps left up to 2e-3 of the side's change and sent 175 of the
grid's 2773 crossings' sides to the linear guess), fewer numpy calls in the labels, the pieces' areas
and weights (byte-identical). Both trees' plans in turn (two live processes, 30 runs each, load 3.6-4.3,
so wall is up to 2x CPU): the aligned plan alone on 50k 98.2 -> 92.4 ms CPU (best; median 140 -> 131),
on 1M 98.7 -> 90.8, bisection 32-33 in both; the 10 wrinkles of the Apply Aging head within the noise
(400 -> 406 ms CPU best, refine stage 390 -> 348 ms wall). What is left is spread: the pieces and
crossings of the two cuts, the transition ring, the fans and flips.
A fourth round, in the transition ring's repair (byte-identical plans: all polygon sides looked at in one
pass and only those with both ends on carriers, the triangulations' angle tables in one pass and
their dynamic programme on nested lists), the two files' runs in turn, CPU best, load 2.4-3.4: on 50k
insert_hanging 4.6 -> 3.1 ms and repair_hanging 9.8 -> 5.5 (aligned plan 91 -> 84); the hm08 presets
(46 lines) 161 -> 84 and 162 -> 82 ms; ten lines on hm08 62 -> 23 and 110 -> 42 ms.
A fifth round (byte-identical plans and stats on the grid, the forehead, the hm08 presets, two stress
sets and the Apply Aging heads: flat gathers and one int64 key sort in the slab cut, the triangles'
smallest angles carried from the fans to the flips and the stats, the fields' values at mesh vertices
from the band's remembered closest points, hanging points read from lists, later flip rounds only
around the active triangles, the carrier table sorted without np.lexsort), the two trees' plans in
turn, best CPU of 8, load 8.7-11: aligned 50k 107.6 -> 85.1 ms, 1M 105.2 -> 92.3, forehead 57.0 ->
52.3, the 10 wrinkles of the Apply Aging head 470.8 -> 379.9 (68k) and 459.3 -> 414.3 (50k);
bisection 36-39 ms on the grids and 233-273 on the heads in both trees.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.sparse.csgraph import dijkstra

from headaging_addon.core import mesh
from headaging_addon.core.refine.plan import prepare_refinement as refine_prepare
from headaging_addon.core.surface import prepare_surface
from headaging_addon.core.wrinkles import erosion as E
from headaging_addon.core.wrinkles.plan import WrinkleSpec, plan_wrinkle_aging

SPEC = dict(
    name="bench",
    points=[[-30.0, -4.0, 0.0], [30.0, 5.0, 0.0]],
    depth=0.4,
    width=5.0,
    taper=10.0,
    resolution=2.0,
)


def wavy_grid(n):
    """(n x n) vertices, unit spacing, centred, gentle waves (normals vary)."""
    c = (np.arange(n) - (n - 1) / 2).astype(np.float64)
    xs, ys = np.meshgrid(c, c)
    z = 3.0 * np.sin(xs / 40.0) * np.cos(ys / 55.0)
    V = np.stack([xs.ravel(), ys.ravel(), z.ravel()], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    F = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1).reshape(-1, 4)
    return (V, *mesh.faces_from_array(F))


def best(fn, repeat=5):
    """Best wall-clock time of ``repeat`` runs, the best CPU time of the runs, and the best-wall
    run's result.

    The CPU time (``time.process_time``) is what an unloaded machine would show when other
    processes share the cores (wall time then includes waiting for a core); the best of the runs
    is the least disturbed one (cache and memory contention still add to it on a busy machine)."""
    best_wall, best_cpu, out = np.inf, np.inf, None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        result = fn()
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        best_cpu = min(best_cpu, cpu)
        if wall < best_wall:
            best_wall, out = wall, result
    return (best_wall, best_cpu), out


def interleaved(fns, repeat=7):
    """:func:`best` of each of ``fns`` with their runs taken in turn (one of each, ``repeat`` times),
    so that both methods meet the same load of a shared machine: a list of ``((wall, cpu), result)``."""
    runs = [[] for _ in fns]
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            runs[i].append(best(fn, 1))
    out = []
    for r in runs:
        wall, cpu = min(t[0][0] for t in r), min(t[0][1] for t in r)
        out.append(((wall, cpu), min(r, key=lambda t: t[0][0])[1]))
    return out


def one_wrinkle(V, fv, fs, surf, spec, method="bisect"):
    aging = plan_wrinkle_aging(V, fv, fs, [spec], surface=surf, method=method)
    n = len(V)
    plan = aging.plan
    moved = aging.moved
    out = V  # displaced in place into a scratch copy by the caller
    base = moved[moved < n]
    E.displace(V, surf.normals, aging.erosion, vertices=base, out=out)
    if plan.n_new_verts:
        Vn = plan.vert_weights @ V
        Nn = plan.vert_weights @ surf.normals
        Nn /= np.linalg.norm(Nn, axis=1, keepdims=True)
        Vn += aging.erosion[n:, None] * Nn
    return aging


def whole_mesh_baseline(V, surf, spec):
    """Full Dijkstra from the line's vertices, factors for every vertex, every vertex moved."""
    from headaging_addon.core.wrinkles.path import wrinkle_path

    path = wrinkle_path(surf, points=spec.points, tolerance=spec.width)
    line = E.Polyline(path.points)
    src = np.unique(
        surf.face_verts[
            np.concatenate([np.arange(surf.face_starts[f], surf.face_starts[f + 1]) for f in path.faces])
        ]
    )

    adj = surf.adjacency()  # the baseline's own preparation, not timed

    def run():
        dist = dijkstra(adj, directed=False, indices=src, min_only=True)
        e = E.wrinkle_erosion(V, surf.normals, line, depth=spec.depth, width=spec.width, taper=spec.taper)
        e[dist > 1.1 * spec.width + 2.0] = 0.0
        return V + e[:, None] * surf.normals

    return best(run, repeat=3)[0][0]


def measure(n_side):
    V, fv, fs = wavy_grid(n_side)
    n = len(V)
    t_prep, surf = best(lambda: prepare_surface(V, fv, fs), repeat=3)
    t = time.perf_counter()
    refine_prepare(n, fv, fs)
    t_rtop = time.perf_counter() - t
    spec = WrinkleSpec(**SPEC)
    work = V.copy()
    for method in ("bisect", "aligned"):
        one_wrinkle(work, fv, fs, surf, spec, method)  # warm-up
    (t_one, aging), (t_al, aging_al) = interleaved(
        [
            lambda: one_wrinkle(work, fv, fs, surf, spec),
            lambda: one_wrinkle(work, fv, fs, surf, spec, "aligned"),
        ]
    )
    t_base = whole_mesh_baseline(V, surf, spec)
    w = aging.wrinkles[0]
    return dict(
        n=n,
        prep=t_prep[0],
        prep_cpu=t_prep[1],
        refine_prep=t_rtop,
        one=t_one[0],
        one_cpu=t_one[1],
        baseline=t_base,
        band=w["band_vertices"],
        visited=w["band_visited"],
        added=w["vertices_added"],
        seconds=w["seconds"],
        aligned=t_al[0],
        aligned_cpu=t_al[1],
        aligned_added=aging_al.plan.n_new_verts,
    )


def main():
    rows = {label: measure(side) for label, side in (("50k", 225), ("1M", 1001))}
    for label, r in rows.items():
        per_m = 1e6 / r["n"]
        stages = ", ".join(f"{k} {1e3 * v:.1f}" for k, v in r["seconds"].items())
        print(
            f"{label:>4}: {r['n']} vertices; prepare_surface {r['prep']:.3f} s = {r['prep'] * per_m:.3f} s/M "
            f"(CPU {r['prep_cpu'] * per_m:.3f} s/M; it includes the refinement's table, alone "
            f"{r['refine_prep'] * per_m:.3f} s/M)"
        )
        print(
            f"      one wrinkle, bisection {1e3 * r['one']:.1f} ms, CPU {1e3 * r['one_cpu']:.1f} ms (band {r['band']} vertices, {r['visited']} visited, "
            f"{r['added']} added; stages ms: {stages})"
        )
        print(
            f"      method='aligned' in the same run: {1e3 * r['aligned']:.1f} ms, CPU {1e3 * r['aligned_cpu']:.1f} ms, "
            f"{r['aligned_added']} added, against the bisection (the earlier default) {1e3 * r['one']:.1f} ms, {r['added']} added "
            f"(aligned {r['one'] / r['aligned']:.2f}x as fast, CPU {r['one_cpu'] / r['aligned_cpu']:.2f}x; "
            f"{r['aligned_added'] / max(r['added'], 1):.2f}x the vertices)"
        )
        print(
            f"      whole-mesh baseline {1e3 * r['baseline']:.1f} ms -> local is {r['baseline'] / r['one']:.1f}x faster"
        )
    print(
        f"1M / 50k one-wrinkle time ratio: {rows['1M']['one'] / rows['50k']['one']:.2f} wall, "
        f"{rows['1M']['one_cpu'] / rows['50k']['one_cpu']:.2f} CPU (target <= 2); "
        f"1M: {1e3 * rows['1M']['one']:.1f} ms wall, {1e3 * rows['1M']['one_cpu']:.1f} ms CPU (target <= 30 ms)"
    )


def forehead():
    """Issue 14's forehead line on the hm08 sample head, today's bisection and the aligned cut in the
    same run: vertices added, best-of-5 plan time, and the worst cross-section (groove bottom above
    the line, crest off its depth; fractions of the depth, 97 sections along the whole line)."""
    from pathlib import Path

    from headaging_addon.core.objfile import read_obj
    from headaging_addon.core.refine import plan as refine
    from headaging_addon.core.wrinkles.path import wrinkle_path
    from headaging_addon.core.wrinkles.rows import cross_sections, densify

    m = read_obj(Path(__file__).resolve().parents[1] / "tests" / "data" / "hm08" / "head_skin.obj")
    points = [[-0.423, 7.94, 1.263], [0.0, 8.0, 1.395], [0.423, 7.94, 1.263]]
    spec = WrinkleSpec(name="forehead", points=points, depth=0.006, width=0.03, taper=0.15)
    surf = prepare_surface(m.V, m.face_verts, m.face_starts)
    path = wrinkle_path(surf, points=points, tolerance=max(spec.width, 2 * surf.edge_length))
    line = E.Polyline(densify(surf, path, spec.width / 4).points)
    arcs = np.linspace(0.02, 0.98, 97) * line.length
    expected = spec.depth * E.taper_weight(arcs, line.length, spec.taper, spec.width)
    out = {}
    work = m.V.copy()
    timed = interleaved(
        [
            lambda method=method: one_wrinkle(work, m.face_verts, m.face_starts, surf, spec, method)
            for method in ("bisect", "aligned")
        ]
    )
    for method, (t, aging) in zip(("bisect", "aligned"), timed):
        plan = aging.plan
        V2 = refine.apply_positions(plan, m.V)
        fv2, fs2 = refine.apply_faces(plan, m.face_verts, m.face_starts)
        bottom, crest = cross_sections(V2, fv2, fs2, aging.erosion, line, spec.width, arcs)
        out[method] = (
            plan.n_new_verts,
            t,
            np.nanmax(bottom) / spec.depth,
            np.nanmax(np.abs(crest - expected)) / spec.depth,
            plan.stats["min_angle_after_deg"],
        )
    (nb, tb, bb, cb, ab), (na, ta, ba, ca, aa) = out["bisect"], out["aligned"]
    print(
        f"forehead line (hm08, width 0.03, depth 0.006): vertices added today {nb}, aligned {na} "
        f"({na / nb:.3f}x); plan {1e3 * tb[0]:.1f} / {1e3 * ta[0]:.1f} ms wall, "
        f"CPU {1e3 * tb[1]:.1f} / {1e3 * ta[1]:.1f} ms (aligned {tb[0] / ta[0]:.2f}x as fast, CPU "
        f"{tb[1] / ta[1]:.2f}x); worst groove bottom "
        f"{bb:.3f} / {ba:.3f}, worst crest error {cb:.3f} / {ca:.3f} of depth; min angle {ab:.1f} / {aa:.2f} deg"
    )


if __name__ == "__main__":
    main()
    forehead()
