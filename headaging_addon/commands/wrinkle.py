"""``headaging wrinkle INPUT -o OUTPUT --spec SPEC.json``: erosion wrinkles from a JSON spec.

SPEC: ``{"wrinkles": [{"name": ..., "points": [[x, y, z], ...], "depth": D, "width": W,
"taper": T}]}``, coordinates in the input's object space (for mesh files: the file's own
coordinates), lengths in its units; points snap to the closest surface point;
``"vertices": [i, ...]`` may replace ``"points"`` (see ``core.wrinkles.spec.parse_spec``).
Original vertices keep their indices in OUTPUT, new ones are appended. A .blend output keeps
the wrinkle list, the ``Wrinkles`` shape key and what Clear Aging needs; a mesh file gets the
aged (displaced) positions. ``--record FILE`` writes the aging record for ``transfer``.
``--remesh curvature`` first re-triangulates the region the wrinkles cover so that its edges
follow the principal curvature directions (no vertex added or moved; recorded in the plan, so
``transfer`` replays it; see ``core.wrinkles.remeshed``); the report's ``remesh`` holds its counts.
``--refine aligned|bisect`` chooses how the band is refined (cut along the line's rows, or
longest-edge bisection; see ``core.wrinkles.plan``); the report's ``refine.method`` names it.
Every output is checked writable before the work and written whole or not at all; OUTPUT may
not be INPUT (refused: headaging never writes over what it reads).
"""

from ..core import atomic
from ..core.jsonfile import read_json  # noqa: F401 (bake and transfer read their JSON files through it)

NAME = "wrinkle"
#: core.wrinkles.plan METHODS and DEFAULT_METHOD (not imported: --help stays light; a test checks they agree)
METHODS = ("aligned", "bisect")
DEFAULT_METHOD = "aligned"
HELP = "add erosion wrinkles from a JSON spec to a head and save the aged head"


def add_arguments(parser):
    parser.add_argument(
        "input", metavar="INPUT", help="head mesh file (.blend, .obj, .ply, .glb, .gltf, .stl)"
    )
    parser.add_argument(
        "-o", "--output", required=True, metavar="OUTPUT", help="aged head (any supported format)"
    )
    parser.add_argument("--spec", required=True, metavar="SPEC.json", help="the wrinkles (JSON)")
    parser.add_argument("--object", metavar="NAME", help="mesh object to age (default: the largest mesh)")
    parser.add_argument("--record", metavar="FILE", help="also write the aging record (JSON) for `transfer`")
    for flag, choices, default, text in _CHOICES:
        parser.add_argument(flag, choices=choices, default=default, help=text)


#: The command's options that take one of a few words: (flag, choices, default, help).
_CHOICES = (
    (
        "--remesh",
        ("none", "curvature"),
        "none",
        "re-triangulate the wrinkles' region along the principal curvature directions first",
    ),
    (
        "--refine",
        METHODS,
        DEFAULT_METHOD,
        f"refinement of the band: cut along the line (aligned) or bisect edges (default {DEFAULT_METHOD})",
    ),
)

#: Largest JSON file read as a spec or record (bytes); a record of the 2M-vertex limit is far smaller.


def check_outputs(args):
    """Before any work: OUTPUT and ``--record`` can be written and name no input nor each other."""
    from ..blender.io import mesh as meshio

    meshio.check_output(args.output, [args.input, args.spec])
    if args.record:
        atomic.check_writable(args.record, "record")
        atomic.refuse_overwrite(args.record, [args.input, args.spec, args.output], "record")


def age_file(input_path, spec_path, object_name=None, remesh="none", refine=DEFAULT_METHOD):
    """Load ``input_path``, set the spec's wrinkles on the head and apply them (``remesh``,
    ``refine``: see :func:`..blender.services.wrinkles.apply_aging`). Returns ``(obj, report)``."""
    from ..blender.io import mesh as meshio
    from ..blender.services import wrinkles as ws

    entries = ws.parse_spec(read_json(spec_path, "spec"))
    ws.ensure_registered()
    meshio.load_file(input_path)
    obj = meshio.pick_object(object_name)
    ws.set_wrinkles_from_spec(obj, entries)
    obj.headaging_wrinkles.remesh = remesh.upper()  # kept in a .blend output: a re-apply remeshes too
    obj.headaging_wrinkles.refine = refine.upper()  # likewise: a re-apply refines the same way
    return obj, ws.apply_aging(obj, remesh=remesh, refine=refine)


def run(args):
    from ..blender.io import mesh as meshio
    from ..blender.services import wrinkles as ws

    check_outputs(args)
    obj, report = age_file(
        args.input,
        args.spec,
        args.object,
        getattr(args, "remesh", "none"),
        getattr(args, "refine", DEFAULT_METHOD),
    )
    record = atomic.dumps_json(ws.aging_record(obj), indent=None) if args.record else None
    with atomic.atomic_paths([args.record] if args.record else []) as tmps:
        if record is not None:
            atomic.write_text(tmps[0], record)
        meshio.save_file(args.output, [obj])  # the record is renamed into place after the mesh
    return {"input": args.input, "output": args.output, "record": args.record, **report}
