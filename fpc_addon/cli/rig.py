"""CLI commands for rigs: ``fpc sample-rig`` writes the procedural sample head to a .blend."""

from __future__ import annotations

import argparse
import time

from ...core.common import outputs
from .arguments import BLEND_OVERWRITE, SEED, add_overwrite, positive_int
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
