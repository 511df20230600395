"""Shard split and the shard option (pure; the render and merge are tested with bpy in
tests/fpc_addon/render/test_shards.py)."""

from __future__ import annotations

import pytest

from fpc.core.rig.shards import parse_shard, shard_range, with_shard


@pytest.mark.parametrize(("samples", "count"), [(1, 1), (5, 3), (10, 10), (2000, 7), (13, 4)])
def test_shards_split_the_samples_into_contiguous_near_equal_blocks(samples, count):
    blocks = [shard_range(i, count, samples) for i in range(1, count + 1)]
    assert blocks[0][0] == 0 and blocks[-1][1] == samples
    assert all(
        a[1] == b[0] for a, b in zip(blocks[:-1], blocks[1:], strict=True)
    )  # no gap, no overlap
    sizes = [end - first for first, end in blocks]
    assert min(sizes) >= 1 and max(sizes) - min(sizes) <= 1


def test_shard_blocks_by_hand():
    assert [shard_range(i, 3, 5) for i in (1, 2, 3)] == [(0, 1), (1, 3), (3, 5)]
    manifest = with_shard({"num_samples": 5, "seed": 1}, 2, 3)
    assert manifest == {
        "num_samples": 5,
        "seed": 1,
        "shard": {"index": 2, "count": 3, "first_sample": 1, "end_sample": 3},
    }


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("3/2", "1 <= I <= N"),
        ("0/2", "1 <= I <= N"),
        ("2", "give the shard as I/N"),
        ("a/b", "give the shard as I/N"),
        ("1/2/3", "give the shard as I/N"),
    ],
)
def test_bad_shard_options_name_the_option(text, message):
    with pytest.raises(ValueError, match=f"--shard '{text}': .*{message}"):
        parse_shard(text)


def test_good_shard_options_and_too_many_shards():
    assert parse_shard(" 2/8 ") == (2, 8) and parse_shard("1/1") == (1, 1)
    with pytest.raises(ValueError, match="--shard 1/6: more shards than the 5 samples"):
        shard_range(1, 6, 5)
