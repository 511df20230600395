"""CLI commands for rigs: ``fpc sample-rig`` writes the procedural sample head to a .blend;
``fpc find-landmarks`` finds a rig's 68 landmark vertices on a front render of it."""

from __future__ import annotations

import argparse
import time

from ...core.common import outputs
from .arguments import BLEND_OVERWRITE, SEED, add_overwrite, add_target, positive_int
from .main import CommandError

MAX_IDENTITIES = 64  # about 10 MB of shape keys each in Blender


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``sample-rig``."""
    p = subparsers.add_parser(
        "sample-rig",
        help="write the built-in sample head (identities sharing ARKit shape keys) to a .blend",
        description=(
            "Build the procedural sample head from code: one mesh object per identity "
            "(FPC_Head_00 is the target rig), 53 ARKit-named shape keys, 68 landmark vertices "
            "in the 'fpc_landmark' attribute, and save it as a .blend."
        ),
    )
    p.add_argument("--out", required=True, help="the .blend file to write")
    p.add_argument(
        "--identities",
        type=positive_int(MAX_IDENTITIES),
        default=8,
        help="number of identities (default 8)",
    )
    p.add_argument("--seed", type=SEED, default=0, help="random seed of the identities (default 0)")
    add_overwrite(p, BLEND_OVERWRITE)
    p.set_defaults(func=run_sample_rig)

    p = subparsers.add_parser(
        "find-landmarks",
        help="find a rig's 68 landmark vertices on a front render of it (the face mesh)",
        description=(
            "Render the target rig from the front (its face along the object's -Y), let the "
            "face mesh read the 68 iBUG points and take the skin's vertex under each. Writes "
            "them into a new .blend (--out, on the target and every identity of the same "
            "topology), as a JSON file (--json) and as a picture to check (--preview). Fix "
            "any point by hand afterwards with the Rig panel's Assign."
        ),
    )
    p.add_argument("--blend", required=True, help="the .blend with the rig")
    add_target(p)
    p.add_argument("--out", help="write the .blend with the landmarks set here")
    p.add_argument("--json", help="write the vertex indices here (a landmark-vertices file)")
    p.add_argument("--preview", help="write the render with the found points here (PNG)")
    p.add_argument(
        "--replace",
        action="store_true",
        help="replace landmarks the rig has already (without it such a rig is refused)",
    )
    add_overwrite(p, f"existing outputs ({BLEND_OVERWRITE})")
    p.set_defaults(func=run_find_landmarks)


def run_sample_rig(args: argparse.Namespace) -> int:
    """Handler of ``fpc sample-rig``; prints one summary line."""
    path = outputs.check_output(
        args.out, outputs.BLEND, overwrite=args.overwrite, size_bytes=args.identities * 4_000_000
    )
    from ..bpy_io import sample_rig

    started = time.monotonic()
    try:
        with outputs.blend_output(path) as tmp:
            objects = sample_rig.save_sample_rig(tmp, identities=args.identities, seed=args.seed)
    except (OSError, RuntimeError) as exc:
        raise CommandError(
            f"{path}: could not write the .blend ({exc}); check the path and free space"
        ) from exc
    keys = len(objects[0].data.shape_keys.key_blocks) - 1
    verts = len(objects[0].data.vertices)
    print(
        f"sample-rig: wrote {path} ({len(objects)} objects, {keys} shape keys, "
        f"{verts} vertices each, {time.monotonic() - started:.1f} s)"
    )
    return 0


def run_find_landmarks(args: argparse.Namespace) -> int:
    """Handler of ``fpc find-landmarks``; prints what it found and wrote."""
    if not (args.out or args.json or args.preview):
        raise CommandError("find-landmarks: give --out, --json or --preview (or several)")
    checks = (
        (args.out, outputs.BLEND, "--out"),
        (args.json, outputs.LANDMARK_VERTICES, "--json"),
        (args.preview, outputs.PNG, "--preview"),
    )
    for path, kind, option in checks:
        if path:
            outputs.check_output(path, kind, overwrite=args.overwrite, option=option)
    from ... import api
    from ..bpy_io import landmarks
    from ..bpy_io.rig import find_identities
    from ..render.landmark_finder import apply_landmarks, find_landmarks, save_vertices

    started = time.monotonic()
    api.open_blend(args.blend, "--blend")
    target = api.target_rig(args.target)
    marked = landmarks.marked_count(target.data)
    if marked and not args.replace:
        raise CommandError(
            f"{target.name}: the rig has {marked} landmarks already; pass --replace to find "
            "them anew (the file given to --blend is never changed)"
        )
    import bpy

    found = find_landmarks(target)
    print(f"find-landmarks: {target.name}: {found.summary()}")
    if args.preview:
        print(f"find-landmarks: wrote {found.preview(args.preview)} (red: read, green: vertices)")
    if args.json:
        print(f"find-landmarks: wrote {save_vertices(args.json, target, found)}")
    if args.out:
        meshes = find_identities(bpy.context.scene, target)
        skipped = apply_landmarks(meshes, found.placement.vertices)
        try:
            with outputs.blend_output(args.out) as tmp:
                bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True)
        except (OSError, RuntimeError) as exc:
            raise CommandError(
                f"{args.out}: could not write the .blend ({exc}); check the path and free space"
            ) from exc
        note = f"; left {', '.join(skipped)} (another topology)" if skipped else ""
        print(
            f"find-landmarks: wrote {args.out} (landmarks on {len(meshes) - len(skipped)} "
            f"objects{note}, {time.monotonic() - started:.1f} s)"
        )
    return 0
