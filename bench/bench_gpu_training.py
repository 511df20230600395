"""Landmark-model training speed on GPUs: iterations/s, fp32 against mixed precision, one
GPU against all of them (torchrun, DistributedDataParallel).

One command: ``python bench/bench_gpu_training.py`` (``--preset paper``, 256 px, four
region models, FOMM's global batch 40 by default). Without a CUDA GPU it says so and
measures nothing. With one it times ``--steps`` steps after ``--warmup`` steps of
synthetic 256 px faces for ``--amp off`` and ``--amp auto`` (bf16 where the GPU has it),
channels-last and two DataLoader workers, then, with several GPUs, the same on all of
them (``torch.distributed.run --nproc_per_node N``, the global batch split over the
processes). Prints one row per run (iterations/s, pairs/s, peak memory per GPU) and
writes them to ``--out`` as JSON. A batch that does not fit is reported and halved.

``--device cpu --tiny`` runs the same code on a 32 px model on the CPU (a check of the
script, not a figure).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run_all import machine_line  # noqa: E402

from fpc.core.motion import distributed  # noqa: E402
from fpc.core.motion.config import TINY_OVERRIDES, make_config  # noqa: E402
from fpc.core.motion.data import TrainingData  # noqa: E402
from fpc.core.motion.synthetic import synthetic_groups  # noqa: E402
from fpc.core.motion.train import Trainer, training_batches  # noqa: E402


def _config(args, batch: int):
    overrides = dict(TINY_OVERRIDES) if args.tiny else {}
    overrides["batch_size"] = batch
    return make_config(args.preset, args.regions, **overrides)


def time_run(args, batch: int, amp: str, world: distributed.World) -> dict:
    """Seconds per step of one configuration in this process (all processes step together)."""
    device = torch.device(args.device)
    if device.type == "cuda":
        device = torch.device("cuda", world.local_rank)
        torch.cuda.set_device(device)
        torch.cuda.reset_peak_memory_stats(device)
    cfg = _config(args, batch)
    data = TrainingData(synthetic_groups(4, 16, cfg.image_size), 0.5, flip=0.5, colour=0.3)
    trainer = Trainer(cfg, device, world, amp, channels_last=device.type == "cuda")
    trainer.steps_per_epoch = cfg.steps_per_epoch(data.num_groups())
    total = args.warmup + args.steps
    batches = iter(training_batches(trainer, data, 0, total, args.workers))
    for _ in range(args.warmup):
        trainer.train_step(next(batches))
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    distributed.barrier()
    start = time.perf_counter()
    for _ in range(args.steps):
        trainer.train_step(next(batches))
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    distributed.barrier()
    seconds = (time.perf_counter() - start) / args.steps
    peak = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else 0.0
    return {
        "preset": args.preset,
        "regions": args.regions,
        "image_size": cfg.image_size,
        "batch": batch,
        "amp": str(trainer.amp_dtype).replace("torch.", "") if trainer.amp_dtype else "fp32",
        "processes": world.size,
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
        "it_per_s": 1.0 / seconds,
        "pairs_per_s": batch / seconds,
        "peak_gib_per_process": peak,
        "loss": trainer.history["total"][-1],
    }


def run_fitting(args, amp: str, world: distributed.World) -> dict:
    """:func:`time_run` at ``--batch``, halved until it fits in GPU memory."""
    batch = args.batch
    while True:
        try:
            return time_run(args, batch, amp, world)
        except torch.cuda.OutOfMemoryError:
            torch.cuda.empty_cache()
            if batch // 2 < world.size:
                return {
                    "amp": amp,
                    "processes": world.size,
                    "batch": batch,
                    "error": "out of memory",
                }
            print(f"batch {batch} does not fit ({amp}); trying {batch // 2}", flush=True)
            batch //= 2


def row(r: dict) -> str:
    if "error" in r:
        return f"{r['processes']} process(es), amp {r['amp']}, batch {r['batch']}: {r['error']}"
    return (
        f"{r['processes']} x {r['device']}, {r['preset']} {r['image_size']} px, regions "
        f"{r['regions']}, batch {r['batch']}, {r['amp']}: {r['it_per_s']:.3f} it/s, "
        f"{r['pairs_per_s']:.1f} pairs/s, peak {r['peak_gib_per_process']:.1f} GiB/process"
    )


def worker(args) -> int:
    """One torchrun process: the multi-GPU rows (rank 0 prints and writes)."""
    world = distributed.world_from_env()
    device = torch.device(args.device if args.device != "cuda" else "cuda")
    if device.type == "cuda":
        device = torch.device("cuda", world.local_rank)
        torch.cuda.set_device(device)
    distributed.init(world, device)
    rows = [run_fitting(args, amp, world) for amp in args.amp]
    if world.main:
        Path(args.worker_out).write_text(json.dumps(rows))
    distributed.shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", choices=("paper", "cpu"), default="paper")
    parser.add_argument("--regions", choices=("all", "full"), default="all")
    parser.add_argument("--batch", type=int, default=40, help="global batch (FOMM vox-256: 40)")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2, help="DataLoader workers per process")
    parser.add_argument("--amp", nargs="+", default=["off", "auto"])
    parser.add_argument(
        "--gpus", type=int, default=0, help="processes of the multi-GPU run (0: all)"
    )
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--tiny", action="store_true", help="32 px model (a check of the script)")
    parser.add_argument("--out", type=Path, default=Path("bench_out/gpu_training.json"))
    parser.add_argument("--worker-out", default="", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker_out:
        return worker(args)
    print(f"machine: {machine_line()}; torch {torch.__version__}")
    if args.device == "cuda" and not torch.cuda.is_available():
        print("no CUDA GPU here: nothing measured (run this on a machine with one)")
        return 0
    count = torch.cuda.device_count() if args.device == "cuda" else max(1, args.gpus)
    rows = []
    for amp in args.amp:
        rows.append(run_fitting(args, amp, distributed.SINGLE))
        print(row(rows[-1]), flush=True)
    processes = args.gpus or count
    if processes > 1:
        out = args.out.with_suffix(".workers.json")
        out.parent.mkdir(parents=True, exist_ok=True)
        command = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
        command += [f"--nproc_per_node={processes}", __file__, "--worker-out", str(out)]
        command += [a for a in (argv if argv is not None else sys.argv[1:])]
        env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
        done = subprocess.run(command, env=env, check=False)
        if done.returncode != 0 or not out.is_file():
            print(f"the {processes}-process run failed (exit {done.returncode})")
        else:
            for r in json.loads(out.read_text()):
                rows.append(r)
                print(row(r), flush=True)
            out.unlink()
    else:
        print("one GPU: no multi-GPU row")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"machine": machine_line(), "rows": rows}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
