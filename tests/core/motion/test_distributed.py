"""Several processes (torchrun's DDP, here gloo on CPU) and DataLoader workers train the
same steps as one process with the same global batch."""

from __future__ import annotations

import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from fpc.core.motion import distributed
from fpc.core.motion.checkpoint import load_checkpoint
from fpc.core.motion.config import TINY_OVERRIDES, make_config
from fpc.core.motion.data import TrainingData
from fpc.core.motion.synthetic import synthetic_groups
from fpc.core.motion.train import StepSampler, train_motion

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY = dict(TINY_OVERRIDES, kp_num_blocks=3, pyramid_scales=(1.0, 0.5), batch_size=4)
STEPS = 4


def _data() -> TrainingData:
    return TrainingData(synthetic_groups(3, 12, 32), 0.5, flip=0.5, colour=0.3)


def _config():
    return make_config("cpu", **TINY)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, out: str, steps: int) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    train_motion(_config(), _data(), out, steps, device="cpu", world=distributed.World(rank, world))


def _run_two_processes(out, steps: int) -> None:
    mp.spawn(_worker, args=(2, _free_port(), str(out), steps), nprocs=2, join=True)


def test_step_sampler_partitions_each_global_batch_like_distributed_sampler():
    one = list(StepSampler(3, 5, 4))
    assert one == [[12, 13, 14, 15], [16, 17, 18, 19]]
    two = [list(StepSampler(3, 5, 4, rank, 2)) for rank in range(2)]
    assert two[0] == [[12, 14], [16, 18]] and two[1] == [[13, 15], [17, 19]]
    for step in range(2):
        assert sorted(two[0][step] + two[1][step]) == one[step]


def test_two_gloo_processes_follow_the_one_process_loss_curve(tmp_path):
    single = train_motion(_config(), _data(), tmp_path / "one.pt", STEPS, device="cpu")
    _run_two_processes(tmp_path / "two.pt", STEPS)
    two = load_checkpoint(tmp_path / "two.pt")
    assert two["iteration"] == STEPS
    # Within float noise (summation order: about 1e-4 relative after 4 steps) ...
    for key in ("total", "reconstruction", "bg", "equivariance_value"):
        one = np.asarray(single.history[key])
        np.testing.assert_allclose(two["history"][key], one, rtol=1e-3, err_msg=key)
    # ... far below how much the loss moves from step to step: the curves agree step by step.
    total = np.asarray(single.history["total"])
    assert np.abs(np.diff(total)).min() > 10 * 1e-3 * total.max()


def test_a_two_process_checkpoint_resumes_in_one_process(tmp_path):
    single = train_motion(_config(), _data(), tmp_path / "one.pt", STEPS, device="cpu")
    _run_two_processes(tmp_path / "mixed.pt", STEPS // 2)
    resumed = train_motion(_config(), _data(), tmp_path / "mixed.pt", STEPS, device="cpu")
    assert resumed.iteration == STEPS
    np.testing.assert_allclose(resumed.history["total"], single.history["total"], rtol=2e-4)


def test_dataloader_workers_draw_the_same_pairs(tmp_path):
    inline = train_motion(_config(), _data(), tmp_path / "a.pt", 2, device="cpu")
    workers = train_motion(_config(), _data(), tmp_path / "b.pt", 2, device="cpu", num_workers=2)
    assert inline.history == workers.history


def test_batch_must_split_over_the_processes():
    from fpc.core.motion.train import Trainer

    with pytest.raises(ValueError, match="batch_size 4 does not split over 3 processes"):
        Trainer(_config(), "cpu", distributed.World(0, 3))


def test_torchrun_runs_the_train_motion_command(tmp_path):
    """The documented command: ``torchrun --nproc_per_node 2 -m fpc.fpc_addon.cli
    train-motion ...`` (here ``python -m torch.distributed.run``, gloo on CPU)."""
    import subprocess
    import sys

    from fpc.core.motion.synthetic import write_synthetic_dataset

    write_synthetic_dataset(tmp_path / "ds", identities=2, samples=4, size=48)
    sets = ["image_size=32", "kp_block_expansion=8", "kp_max_features=32"]
    sets += ["dm_block_expansion=8", "dm_max_features=32", "dm_num_blocks=2"]
    sets += ["gen_block_expansion=8", "gen_max_features=32", "gen_bottleneck_blocks=1"]
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    command += ["--nproc_per_node=2", "-m", "fpc.fpc_addon.cli", "train-motion"]
    command += ["--data", str(tmp_path / "ds"), "--out", str(tmp_path / "m.pt")]
    command += ["--regions", "full", "--iterations", "2", "--device", "cpu", "--threads", "1"]
    for item in sets:
        command += ["--set", item]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.count("over 2 process(es)") == 1  # only the main process prints
    data = load_checkpoint(tmp_path / "m.pt")
    assert data["iteration"] == 2 and len(data["history"]["total"]) == 2
