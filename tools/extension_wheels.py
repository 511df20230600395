"""Download the wheels ``blender_manifest.toml`` lists into ``wheels/`` (``make wheels``).

The manifest is the one list: each ``./wheels/<file>.whl`` is fetched with ``pip download``
for the wheel's own platform tag and Blender's Python (3.11), without dependencies (numpy
is bundled in Blender). Files already there are kept; pip's cache makes a second run
fast. Nothing is downloaded when the extension runs.

    python tools/extension_wheels.py [--source-dir DIR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PYTHON_VERSION = "3.11"  # Blender 4.2 to 5.0


def manifest_wheels(source: Path) -> list[Path]:
    """The wheel paths of ``source/blender_manifest.toml``, resolved under ``source``."""
    manifest = tomllib.loads((source / "blender_manifest.toml").read_text(encoding="utf-8"))
    return [(source / w).resolve() for w in manifest.get("wheels", [])]


def requirement_and_platform(wheel: Path) -> tuple[str, str]:
    """``("name==version", first platform tag)`` from a wheel file name (PEP 427)."""
    parts = wheel.stem.split("-")
    name, version, platform = parts[0], parts[1], parts[-1]
    return f"{name.replace('_', '-')}=={version}", platform.split(".")[0]


def fetch(wheel: Path) -> None:
    """``pip download`` the one file ``wheel`` into its folder; SystemExit if pip gives
    another file (the manifest names a wheel PyPI does not have)."""
    requirement, platform = requirement_and_platform(wheel)
    wheel.parent.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps"]
    command += ["--only-binary=:all:", "--implementation", "cp", "--python-version"]
    command += [PYTHON_VERSION, "--platform", platform, "--dest", str(wheel.parent), requirement]
    subprocess.run(command, check=True)
    if not wheel.is_file():
        raise SystemExit(f"{wheel.name}: pip downloaded another file for {requirement} {platform}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source-dir", type=Path, default=ROOT)
    args = parser.parse_args(argv)
    for wheel in manifest_wheels(args.source_dir):
        if not wheel.is_file():
            fetch(wheel)
        print(f"{wheel.name}: {wheel.stat().st_size / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
