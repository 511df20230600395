"""A stand-in for the ``fpc`` worker in job tests: FPC progress lines, resumable state.

``python fake_worker.py --state FILE --total N [--stop-at K] [--gate FILE] [--fail MSG]``
does ``N`` units of work, one FPC-PROGRESS line each, keeping the count of finished units
in ``--state`` (so a rerun resumes, like every FPC job). ``--stop-at K`` waits after
unit ``K`` until it is terminated (SIGTERM, the UI's Cancel) or ``--gate`` appears;
``--fail`` ends with an ``fpc: error:`` line and exit code 2 after the first unit;
``--delay S`` takes ``S`` seconds a unit.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

PROGRESS_PREFIX = "FPC-PROGRESS "  # core/common/progress.py (kept free of imports here)


def progress(done: int, total: int, start: int) -> None:
    payload = {"label": "fake", "done": done, "total": total, "message": f"unit {done}"}
    payload["start"] = start
    sys.stdout.write(PROGRESS_PREFIX + json.dumps(payload) + "\n")
    sys.stdout.flush()


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--state", type=Path, required=True)
    parser.add_argument("--total", type=int, required=True)
    parser.add_argument("--stop-at", type=int, default=-1)
    parser.add_argument("--gate", type=Path)
    parser.add_argument("--fail", default="")
    parser.add_argument("--delay", type=float, default=0.0)
    args = parser.parse_args()

    done = start = int(args.state.read_text()) if args.state.is_file() else 0

    def terminated(signum, frame):
        print(f"cancelled at {done}; re-run to resume", flush=True)
        sys.exit(1)

    signal.signal(signal.SIGTERM, terminated)
    print(f"resuming at {start}" if start else "starting", flush=True)
    progress(done, args.total, start)
    while done < args.total:
        time.sleep(args.delay)
        done += 1
        tmp = args.state.with_suffix(".tmp")
        tmp.write_text(str(done))
        os.replace(tmp, args.state)
        progress(done, args.total, start)
        if args.fail:
            print(f"fpc: error: {args.fail}", file=sys.stderr, flush=True)
            return 2
        if done == args.stop_at:
            while args.gate is None or not args.gate.exists():
                time.sleep(0.02)
    print("done", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
