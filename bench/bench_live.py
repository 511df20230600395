"""Live capture with a 640x480 recording played as a camera: the sustained frame rate,
the latency from frame read to weights applied on the rig, dropped frames, memory over
the run, and the live weights against the offline ``fpc capture`` of the same video.

The shipped GRID clip is played forward and back, scaled into 640x480 at ``--fps`` (default
30: a webcam's rate; the clip's own is 25, so it plays faster), for ``--minutes``
(default 1; the issue's drift check is ``--minutes 10``), and played in real time by
:func:`fpc.api.live` onto the sample rig; each solved frame is applied to the rig's shape
keys in this process, as Blender's timer does. The offline capture of the same video
(:func:`fpc.api.capture`) is solved beside it twice: with the same neutral (its rest face
from the first second, as live: then only the filter differs) and with its default (the
rest face chosen over the whole take). Per key that moves (std > 0.02) the Pearson r of
live against offline is reported at lag 0-2 frames (the causal filter's delay), and with
each key at its own best lag of the three (keys have their own filter settings). The
run's recorded weights (the frames' own before the filters, filtered forward and back
when the run ends: what Record writes and ``fpc live --json`` saves) are compared at lag
0.

usage: python bench/bench_live.py --out DIR [--minutes 1] [--fps 30]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_long_take import write_take  # noqa: E402
from run_all import machine_line  # noqa: E402

SIZE = (640, 480)


def rss_mb() -> float:
    """This process's resident memory now, MB (Linux /proc)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench_out/live"))
    parser.add_argument("--minutes", type=float, default=1.0)
    parser.add_argument("--fps", type=float, default=30.0, help="the camera's rate")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    import bpy

    from fpc import api
    from fpc.core.pipeline.live import on_every_frame
    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig

    blend = args.out / "sample_rig.blend"
    save_sample_rig(blend)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    frames = int(round(args.minutes * 60.0 * args.fps))
    video = write_take(args.out / f"live_{args.minutes:g}min_{args.fps:g}fps.mp4", frames,
                       args.fps, SIZE)  # fmt: skip
    target = api.target_rig()
    examples, encoder = api.live_rig(target, cache=args.out / "cache")
    blocks = target.data.shape_keys.key_blocks
    names = examples.key_names
    index, weights, latencies, memory = [], [], [], []
    started = time.monotonic()

    def apply(frame, i: int) -> None:  # what Blender's timer does with a frame
        for name, value in zip(names, frame.weights, strict=True):
            blocks[name].value = float(value)
        latencies.append(time.monotonic() - frame.time)
        index.append(i)
        weights.append(frame.weights)
        if not memory or time.monotonic() - memory[-1][0] - started >= 10.0:
            memory.append((time.monotonic() - started, rss_mb()))

    result = api.live(
        target, video=video, realtime=True, encoder=encoder, examples=examples, on_frame=apply,
    )  # fmt: skip
    stats = result.stats
    lat = np.array(latencies) * 1000.0
    minute = max(1, int(args.fps * 60 * 0.9))
    first, last = lat[: min(len(lat), minute)], lat[-min(len(lat), minute) :]
    mem = np.array(memory)
    slope = float(np.polyfit(mem[1:, 0] / 60.0, mem[1:, 1], 1)[0]) if len(mem) > 3 else 0.0

    idx = np.array(index)
    rows = np.arange(idx[0], idx[-1] + 1)
    # a row for each source frame, those the solve dropped filled in (as result.weights)
    live_full = on_every_frame(idx, np.array(weights, np.float32), idx[0], idx[-1])
    recorded_full = result.weights
    calibrated = int(args.fps)  # the first second calibrates the rest face
    offline_s, comparisons = {}, {}
    for name, seconds in (("same neutral", 1.0), ("whole take", None)):
        t0 = time.monotonic()
        offline = api.capture(
            video, target, take=args.out / f"{video.stem}.fpctake", cache=args.out / "cache",
            calibration_s=seconds, apply_to_rig=False,
        ).weights[rows]  # fmt: skip
        offline_s[name] = time.monotonic() - t0
        moving = np.flatnonzero(offline[calibrated:].std(0) > 0.02)

        def keys_r(a: np.ndarray, b: np.ndarray, keys=moving) -> np.ndarray:
            return np.array([np.corrcoef(a[:, j], b[:, j])[0, 1] for j in keys])

        def below(r: np.ndarray, keys=moving) -> dict[str, float]:
            return {names[j]: round(float(x), 3) for j, x in zip(keys, r, strict=True) if x < 0.95}

        def summary(r: np.ndarray) -> dict:
            return {"median": float(np.median(r)), "min": float(r.min()), "below_0.95": below(r)}

        by_lag = {
            lag: keys_r(offline[calibrated : len(offline) - lag], live_full[calibrated + lag :])
            for lag in (0, 1, 2)
        }
        best = max(by_lag, key=lambda k: np.median(by_lag[k]))
        solved = np.isin(rows, idx)[calibrated:]  # leaving out the frames the live run dropped
        recorded = keys_r(offline[calibrated:], recorded_full[calibrated:])
        recorded_solved = keys_r(offline[calibrated:][solved], recorded_full[calibrated:][solved])
        # each key at its own filter's delay (the jaw's faster filter lags less)
        own = np.max(np.stack(list(by_lag.values())), 0)
        comparisons[name] = {
            "keys_moving": int(len(moving)),
            "r": {
                str(k): {"median": float(np.median(v)), "min": float(v.min())}
                for k, v in by_lag.items()
            },
            "best_lag": int(best),
            "below_0.95_at_best_lag": below(by_lag[best]),
            "recorded": {**summary(recorded), "solved_frames_only": summary(recorded_solved)},
            "own_lag": summary(own),
        }
    report = {
        "machine": machine_line(),
        "minutes": args.minutes,
        "video": f"{SIZE[0]}x{SIZE[1]} at {args.fps:g} fps",
        "stats": stats,
        "dropped_frames": [int(i) for i in np.setdiff1d(rows, idx)],  # source frame indices
        "latency_applied_ms": {
            "p50": float(np.percentile(lat, 50)),
            "p95": float(np.percentile(lat, 95)),
            "p95_first_minute": float(np.percentile(first, 95)),
            "p95_last_minute": float(np.percentile(last, 95)),
        },
        "memory_mb": {"start": float(mem[0, 1]), "end": float(mem[-1, 1]), "mb_per_minute": slope},
        "offline_capture_s": offline_s,
        "live_vs_offline": comparisons,
    }
    (args.out / "live.json").write_text(json.dumps(report, indent=1))
    lm = report["latency_applied_ms"]
    print(f"machine: {report['machine']}")
    print(f"live, {args.minutes:g} min of {report['video']} played as a camera:")
    print(
        f"  {stats['fps']} fps sustained, {stats['dropped']} of {stats['read']} frames dropped, "
        f"face in {stats['faces']} of {stats['solved']}"
    )
    if report["dropped_frames"]:
        print(f"  dropped: source frames {report['dropped_frames']}")
    print(
        f"  latency read -> applied: {lm['p50']:.0f} ms median, {lm['p95']:.0f} ms p95 "
        f"(first minute {lm['p95_first_minute']:.0f}, last {lm['p95_last_minute']:.0f})"
    )
    print(f"  memory {mem[0, 1]:.0f} -> {mem[-1, 1]:.0f} MB ({slope:+.1f} MB a minute)")
    for name, c in comparisons.items():
        for lag, r in c["r"].items():
            print(
                f"  live vs offline capture ({name}), lag {lag}: median r {r['median']:.3f}, "
                f"min {r['min']:.3f} over {c['keys_moving']} moving keys"
            )
        below = c["below_0.95_at_best_lag"]
        print(f"    keys below 0.95 at lag {c['best_lag']}: {len(below)} {below}")
        o = c["own_lag"]
        print(
            f"    each key at its best lag (0-2): median r {o['median']:.3f}, min {o['min']:.3f}; "
            f"below 0.95: {len(o['below_0.95'])} {o['below_0.95']}"
        )
        o = c["recorded"]
        print(
            f"    recorded (filtered forward and back at the end), lag 0: median r "
            f"{o['median']:.3f}, min {o['min']:.3f}; below 0.95: {len(o['below_0.95'])} "
            f"{o['below_0.95']}"
        )
        o = o["solved_frames_only"]
        print(
            f"      on the frames live solved (not the dropped ones): median r {o['median']:.3f}, "
            f"min {o['min']:.3f}; below 0.95: {len(o['below_0.95'])} {o['below_0.95']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
