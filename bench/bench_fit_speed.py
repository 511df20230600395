"""The landmark fit's solver (``core.solve.landmark_fit``): its in-place FISTA against the
same iteration written out as array expressions, side by side on the same problems.

The fit's problem has the ICT rig's size (53 keys, 62 landmark motions a half). Two
cases: one frame (a live frame, where numpy's cost per call is the time) and a block of
3,000 frames (an offline take). The two must give the same weights bit for bit; the
bench says so, then prints the milliseconds of each (the fastest of ``--repeats``) and
the speed-up. No data needed.

Usage: ``python bench/bench_fit_speed.py [--out DIR] [--repeats 5]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run_all import machine_line  # noqa: E402

KEYS, MOTIONS = 53, 62


def written_out(offsets, basis, ridge, iterations, sparsity) -> np.ndarray:
    """The fit's FISTA as array expressions (a new array at each step)."""
    y, b = np.asarray(offsets, np.float64), np.asarray(basis, np.float64)
    gram = b @ b.T + ridge * np.eye(len(b))
    step = 1.0 / float(np.linalg.eigvalsh(gram).max())
    rhs = y @ b.T - sparsity
    w = np.zeros_like(rhs)
    z, t = w.copy(), 1.0
    for _ in range(iterations):
        w_next = np.clip(z - step * (z @ gram - rhs), 0.0, 1.0)
        t_next = (1.0 + np.sqrt(1.0 + 4.0 * t * t)) / 2.0
        z = w_next + ((t - 1.0) / t_next) * (w_next - w)
        w, t = w_next, t_next
    return w.astype(np.float32)


def fastest_ms(run, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - started)
    return best * 1000.0


def main(argv: list[str] | None = None) -> int:
    from fpc.core.solve import landmark_fit

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out/fit_speed"))
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    basis = rng.normal(scale=0.05, size=(KEYS, MOTIONS))
    settings = (landmark_fit.DEFAULT_RIDGE, landmark_fit.ITERATIONS, landmark_fit.DEFAULT_SPARSITY)
    report = {"machine": machine_line(), "keys": KEYS, "motions": MOTIONS, "cases": {}}
    print(f"machine: {report['machine']}")
    for name, frames, repeats in (
        ("1 frame", 1, 20 * args.repeats),
        ("3000 frames", 3000, args.repeats),
    ):
        offsets = rng.normal(scale=0.05, size=(frames, MOTIONS))
        shipped = landmark_fit.fit_weights(offsets, basis, *settings)
        same = bool(np.array_equal(shipped, written_out(offsets, basis, *settings)))
        plain_ms = fastest_ms(lambda o=offsets: written_out(o, basis, *settings), repeats)
        fit_ms = fastest_ms(
            lambda o=offsets: landmark_fit.fit_weights(o, basis, *settings), repeats
        )
        report["cases"][name] = {
            "identical": same,
            "written_out_ms": plain_ms,
            "in_place_ms": fit_ms,
            "speedup": plain_ms / fit_ms,
        }
        print(
            f"fit of {name}: written out {plain_ms:.2f} ms, in place {fit_ms:.2f} ms "
            f"({plain_ms / fit_ms:.2f}x); same weights: {same}"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fit_speed.json").write_text(json.dumps(report, indent=1))
    return 0 if all(c["identical"] for c in report["cases"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
