"""Datasets rendered in shards (one per farm machine) and merged into one.

A shard is an ordinary dataset folder whose manifest carries ``"shard": {"index",
"count", "first_sample", "end_sample"}``: it holds the full ``poses.npy`` and manifest of
the whole dataset (every sample's pose, noise and mirroring depend only on the seed and
the sample count, never on which samples a machine renders) and the images of samples
``first_sample <= s < end_sample`` only. Shard ``I`` of ``N`` (1-based) gets the ``I``-th
of ``N`` contiguous, near-equal blocks of sample indices. :func:`merge_shards` checks that
the shards belong together and copies their files into one dataset, identical (manifest
apart from ``created_by``, arrays and image bytes) to a single-machine render of the same
parameters.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..common.fileio import atomic_write
from .dataset import _VOLATILE_KEYS, Dataset, DatasetError, manifest_differences

SHARD_KEY = "shard"


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` -> ``(I, N)`` with ``1 <= I <= N``; ValueError naming the option otherwise."""
    parts = str(text).strip().split("/")
    try:
        index, count = (int(p) for p in parts)
    except ValueError:
        raise ValueError(
            f"--shard {text!r}: give the shard as I/N, e.g. 2/8 for the second of eight"
        ) from None
    if count < 1 or not 1 <= index <= count:
        raise ValueError(f"--shard {text!r}: I/N needs N >= 1 and 1 <= I <= N")
    return index, count


def shard_range(index: int, count: int, samples: int) -> tuple[int, int]:
    """``(first, end)`` sample indices of shard ``index`` (1-based) of ``count`` over
    ``samples`` samples: contiguous blocks whose sizes differ by at most one."""
    if not 1 <= index <= count:
        raise ValueError(f"shard {index}/{count}: need 1 <= I <= N")
    if count > samples:
        raise ValueError(f"--shard {index}/{count}: more shards than the {samples} samples")
    return (index - 1) * samples // count, index * samples // count


def with_shard(manifest: dict, index: int, count: int) -> dict:
    """A copy of a dataset ``manifest`` marked as shard ``index`` of ``count``."""
    first, end = shard_range(index, count, int(manifest["num_samples"]))
    entry = {"index": int(index), "count": int(count), "first_sample": first, "end_sample": end}
    return {**manifest, SHARD_KEY: entry}


def sample_block(manifest: dict) -> range:
    """The samples a dataset folder renders: all, or a shard's block."""
    shard = manifest.get(SHARD_KEY)
    if not shard:
        return range(int(manifest["num_samples"]))
    return range(int(shard["first_sample"]), int(shard["end_sample"]))


def block_missing(dataset: Dataset) -> list[tuple[int, int]]:
    """``(identity, sample)`` of the images still to render in ``dataset``'s own block
    (a whole dataset: all of :meth:`Dataset.missing`; a shard counts as incomplete
    there, so nothing trains on it by mistake)."""
    block = sample_block(dataset.manifest)
    return [(i, s) for i, s in dataset.missing() if s in block]


def _whole(manifest: dict) -> dict:
    """The manifest without its shard entry and without the entries a dataset writes for
    itself (``created_by``, checksums): what a whole dataset of the render holds."""
    volatile = set(_VOLATILE_KEYS) | {SHARD_KEY}
    return {k: v for k, v in manifest.items() if k not in volatile}


def _copy(src: Path, dst: Path) -> None:
    with open(src, "rb") as source:
        atomic_write(dst, lambda f: shutil.copyfileobj(source, f))


def merge_shards(
    out: str | Path,
    shard_dirs: Sequence[str | Path],
    overwrite: bool = False,
    on_update: Callable[[int, int, str], None] | None = None,
) -> Dataset:
    """Merge the complete shards ``shard_dirs`` (all ``N`` of one render) into ``out``.

    Refuses (:class:`DatasetError`, naming the folder) a folder that is no shard, shards
    of different renders, missing or repeated shards and unfinished ones. ``out`` is
    created like any dataset (resumed when it holds the same dataset; ``overwrite``
    replaces another one); images already merged are kept, so an interrupted merge
    resumes. Every image is checked against the size and SHA-256 its shard recorded
    (:meth:`Dataset.check_image`) before it is copied. ``on_update(done, total, message)``
    reports the images copied."""
    if not shard_dirs:
        raise DatasetError("merge: no shard folders given; list every shard folder of the render")
    out = Path(out)
    shards = [Dataset.open(d) for d in shard_dirs]
    for ds in shards:
        if SHARD_KEY not in ds.manifest:
            raise DatasetError(
                f"{ds.root}: is a whole dataset, not a shard (rendered without --shard)"
            )
        if out.resolve() == ds.root.resolve():
            raise DatasetError(f"{out}: is one of the shards; merge into a new folder")
    first = shards[0]
    count = int(first.manifest[SHARD_KEY]["count"])
    for ds in shards[1:]:
        diff = manifest_differences(_whole(first.manifest), _whole(ds.manifest))
        if diff or not np.array_equal(first.poses, ds.poses):
            raise DatasetError(
                f"{ds.root}: is a shard of another render than {first.root} "
                f"({', '.join(diff) or 'poses'} differ); merge the shards of one render"
            )
        if int(ds.manifest[SHARD_KEY]["count"]) != count:
            raise DatasetError(
                f"{ds.root}: is a shard of {ds.manifest[SHARD_KEY]['count']}, not {count}"
            )
    indices = sorted(int(ds.manifest[SHARD_KEY]["index"]) for ds in shards)
    repeated = sorted({i for i in indices if indices.count(i) > 1})
    if repeated:
        raise DatasetError(f"merge: shard {repeated[0]}/{count} is given more than once")
    absent = sorted(set(range(1, count + 1)) - set(indices))
    if absent:
        listed = ", ".join(f"{i}/{count}" for i in absent)
        raise DatasetError(f"merge: shards {listed} are missing; render them and list every shard")
    for ds in shards:
        left = len(block_missing(ds))
        if left:
            raise DatasetError(
                f"{ds.root}: shard {ds.manifest[SHARD_KEY]['index']}/{count} has {left} images "
                "still to render; re-run its render-dataset command to finish it"
            )
    manifest = _whole(first.manifest)
    manifest["created_by"] = {"tool": "fpc merge-dataset", "time": time.time(), "shards": count}
    merged = Dataset.create(out, manifest, first.poses, first.library_weights(), overwrite)
    todo = set(merged.missing())
    total, done = len(merged.identities) * merged.num_samples, 0
    for ds in sorted(shards, key=lambda d: d.manifest[SHARD_KEY]["index"]):
        entry = ds.manifest[SHARD_KEY]
        for i in range(len(ds.identities)):
            for s in range(entry["first_sample"], entry["end_sample"]):
                if (i, s) in todo:
                    ds.check_image(i, s)  # a damaged image is named, never merged
                    _copy(ds.image_path(i, s), merged.image_path(i, s))
                    _copy(ds.sidecar_path(i, s), merged.sidecar_path(i, s))  # second
                done += 1
                if on_update is not None:
                    on_update(done, total, f"identity {i} sample {s}")
    merged.assemble_landmarks()
    return merged
