"""Run every benchmark under bench/ and keep their reports together.

Usage: ``python bench/run_all.py --out bench_out [--data PATH] [--only NAME ...]``.
Each ``bench_*.py`` prints its own table (metrics and ratios measured side by side);
this script runs them one after the other, tees each output to ``<out>/<name>.txt``
and prints the machine they ran on.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def machine_line() -> str:
    """One line naming the machine the figures come from."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.system()} {platform.machine()}, {os.cpu_count()} cores, {cpu}, Python {platform.python_version()}"


# Benches left out of a plain run for their length (run with --only NAME).
LONG = {
    "table1": "about three hours on two cores: five landmark models trained",
    "long_take": "about 40 minutes on two cores and a few GB of disk: an hour of 1080p video",
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out"))
    parser.add_argument(
        "--data", type=Path, default=None, help="shared data folder (FPC_BENCH_DATA)"
    )
    parser.add_argument("--only", nargs="*", default=None, help="bench names, e.g. render solve")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if args.data is not None:
        env["FPC_BENCH_DATA"] = str(args.data.resolve())
    print(f"machine: {machine_line()}")
    scripts = sorted(HERE.glob("bench_*.py"))
    if args.only:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in args.only]
    else:
        for name, duration in LONG.items():
            print(f"{name}: skipped ({duration}); run it with `--only {name}`")
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") not in LONG]
    failed = []
    for script in scripts:
        name = script.stem.removeprefix("bench_")
        print(f"\n=== {name} ===", flush=True)
        out_dir = args.out / name
        out_dir.mkdir(exist_ok=True)
        proc = subprocess.run(
            [sys.executable, str(script), "--out", str(out_dir)],
            env=env,
            capture_output=True,
            text=True,
        )
        sys.stdout.write(proc.stdout)
        (args.out / f"{name}.txt").write_text(proc.stdout + proc.stderr)
        if proc.returncode != 0:
            failed.append(name)
            sys.stdout.write(proc.stderr[-2000:])
    if failed:
        print(f"\nfailed: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
