"""The landmark model's inference speed-ups: the precision it computes in, and batches
run in parallel streams (issue 22's speed on long clips)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpc.core.common import regions as R
from fpc.core.motion.config import TINY_OVERRIDES, make_config
from fpc.core.motion.inference import (
    PRECISION_ENV,
    MotionModel,
    inference_precision,
    map_in_streams,
)
from fpc.core.motion.model import MotionNetwork


def test_precision_is_fp32_unless_bf16_is_asked_for(monkeypatch):
    monkeypatch.delenv(PRECISION_ENV, raising=False)
    assert inference_precision() == "fp32" and inference_precision("bf16") == "bf16"
    monkeypatch.setenv(PRECISION_ENV, " BF16 ")
    assert inference_precision("auto") == "bf16"
    assert inference_precision("fp32") == "fp32"  # an explicit choice wins
    assert MotionModel(MotionNetwork(make_config("cpu", **TINY_OVERRIDES))).precision == "bf16"
    monkeypatch.setenv(PRECISION_ENV, "half")
    with pytest.raises(ValueError, match=f"'half' \\({PRECISION_ENV}\\?\\); choose fp32 or bf16"):
        inference_precision()


def _tiny_model(precision: str) -> MotionModel:
    torch.manual_seed(0)
    return MotionModel(MotionNetwork(make_config("cpu", **TINY_OVERRIDES)), precision=precision)


def test_bf16_keypoints_are_float32_and_near_the_fp32_ones(one_torch_thread):
    """bf16 runs the convolutions only: keypoints, Jacobians and the flow stay float32,
    so the keypoints move by far less than a pixel of the 32 px model."""
    exact, fast = _tiny_model("fp32"), _tiny_model("bf16")
    fast.net.load_state_dict(exact.net.state_dict())
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (4, 64, 64, 3), dtype=np.uint8)
    for shifted in (False, True):
        want, got = exact.keypoints(images, shifted), fast.keypoints(images, shifted)
        for region in R.REGIONS:
            kp, jac = got[region]
            assert kp.dtype == np.float32 and jac.dtype == np.float32
            assert not np.array_equal(kp, want[region][0])  # bf16 did run
            np.testing.assert_allclose(kp, want[region][0], atol=2 / 32)
            np.testing.assert_allclose(jac, want[region][1], atol=0.05)
    out = fast.transfer(images[0], images[1:])
    assert out.dtype == np.uint8 and out.shape == (3, 32, 32, 3)
    assert np.abs(out.astype(int) - exact.transfer(images[0], images[1:])).mean() < 2


def test_streams_keep_the_order_use_one_thread_each_and_restore_the_count():
    before = torch.get_num_threads()
    read, seen = [], []

    def items():
        for i in range(9):
            read.append(i)
            yield i

    def work(i: int) -> int:
        seen.append(torch.get_num_threads())
        return i * i

    results = []
    for value in map_in_streams(work, items(), streams=2):
        assert len(read) <= len(results) + 3  # read ahead by at most the streams
        results.append(value)
    assert results == [i * i for i in range(9)] and set(seen) == {1}
    assert torch.get_num_threads() == before

    def fails(i: int) -> int:
        if i == 3:
            raise RuntimeError("frame 3 is damaged")
        return i

    with pytest.raises(RuntimeError, match="frame 3 is damaged"):
        list(map_in_streams(fails, range(9), streams=2))
    assert torch.get_num_threads() == before
    assert list(map_in_streams(work, range(3), streams=1)) == [0, 1, 4]
