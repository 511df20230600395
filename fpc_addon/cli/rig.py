"""CLI commands for rigs: ``fpc sample-rig`` writes the procedural sample head to a .blend."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from .main import CommandError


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
    p.add_argument("--identities", type=int, default=8, help="number of identities (default 8)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the identities (default 0)")
    p.set_defaults(func=run_sample_rig)


def _check_out(out: str) -> Path:
    path = Path(out).expanduser()
    if path.is_dir():
        raise CommandError(
            f"{path}: is a folder; pass a file name such as {path / 'sample_rig.blend'}"
        )
    if path.suffix.lower() != ".blend":
        raise CommandError(f"{path}: the output must be a .blend file; pass --out NAME.blend")
    parent = path.resolve().parent
    existing = parent
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK):
        raise CommandError(
            f"{path}: cannot write into {existing}; choose a writable folder for --out"
        )
    return path


def run_sample_rig(args: argparse.Namespace) -> int:
    """Handler of ``fpc sample-rig``; prints one summary line."""
    if args.identities < 1:
        raise CommandError(f"--identities {args.identities}: need at least 1 identity")
    path = _check_out(args.out)
    from ..bpy_io import sample_rig

    started = time.monotonic()
    try:
        objects = sample_rig.save_sample_rig(path, identities=args.identities, seed=args.seed)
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
