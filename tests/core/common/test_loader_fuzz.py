"""Seeded fuzz of every loader: byte flips and truncations of each file type FPC reads.

Each case writes a small valid file, damages a copy (flip one to three bytes, or cut it
short) and loads it. The loader must either give exactly the original content (the
damage hit bytes that carry nothing, such as JSON whitespace or a zip timestamp) or
raise :class:`FormatError` naming the file; resume files are set aside with a
:class:`DamagedFileWarning` instead. Any other exception fails the test.
"""

from __future__ import annotations

import dataclasses
import shutil
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from fpc.core.common import fileio, integrity
from fpc.core.common.fileio import FormatError
from fpc.core.common.regions import HALVES
from fpc.core.expression import encoder as enc
from fpc.core.expression import training
from fpc.core.motion import checkpoint, status
from fpc.core.motion.train import _resume_from
from fpc.core.rig.dataset import Dataset, DatasetError, make_manifest
from fpc.core.rig.poses import augment
from fpc.core.rig.spec import RigSpec
from fpc.core.solve import export, keyframes
from fpc.core.solve.inputs import SolveInputs
from fpc.core.take import preprocess, store

CASES = 40  # damaged copies per file
KEYS = ["browDown_L", "jawOpen", "mouthSmile_L"]


def canonical(value):
    """Plain nested data for comparing loaded content exactly (NaN equals NaN)."""
    if isinstance(value, torch.Tensor):
        return ("tensor", str(value.dtype), canonical(value.detach().numpy()))
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, dict):
        return {k: canonical(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [canonical(v) for v in value]
    if dataclasses.is_dataclass(value):
        return canonical(dataclasses.asdict(value))
    if isinstance(value, float) and value != value:
        return "nan"
    return value


# --------------------------------------------------------------- the file types
# A maker writes valid files into a folder; a loader reads the whole thing back from a
# folder and returns its content.


def make_take(root: Path) -> None:
    t = 4
    landmarks = np.random.default_rng(0).uniform(0, 255, (t, 68, 2)).astype(np.float32)
    arrays = {
        "status": np.zeros(t, np.int8),
        "detected": np.ones(t, bool),
        "examined": np.ones(t, bool),
        "raw_landmarks": landmarks,
        "crop_boxes": np.tile(np.float32([0, 0, 100, 100]), (t, 1)),
        "landmarks": landmarks,
        **{f"mask_{r}": np.zeros((0, 8), np.uint8) for r in store.MASK_REGIONS},
    }
    meta = {"format": store.TAKE_FORMAT, "version": store.TAKE_VERSION, "frame_count": t}
    preprocess._write(root, {**meta, "fps": 25.0, "margin": 8.0}, arrays)


def load_take(root: Path):
    take = store.Take.open(root)
    return take.meta, take.landmarks, take.crop_boxes, take.status, take._packed


def make_dataset(root: Path, landmarks: bool = False) -> None:
    rig = RigSpec.from_names(KEYS)
    library = np.eye(len(KEYS), dtype=np.float32)
    poses, recipes = augment(library, rig, 2, seed=0)
    camera = {"fx": 50.0, "fy": 50.0, "cx": 16, "cy": 16, "matrix_object": np.eye(4).tolist()}
    lib = {"source": "test", "pose_names": ["a", "b", "c"], "weights_file": "library.npy"}
    ids = [{"name": n, "has_landmarks": True} for n in "AB"]
    manifest = make_manifest(rig, ids, 32, "workbench", camera, lib, 0, 0.1, 0.5, recipes)
    ds = Dataset.create(root, manifest, poses, library)
    for i, s in ds.missing():
        ds.image_path(i, s).parent.mkdir(parents=True, exist_ok=True)
        ds.image_path(i, s).write_bytes(b"")  # the images are PNGs of their own
        ds.write_sidecar(i, s, np.full((68, 2), 10 * i + s, np.float32))
    if landmarks:
        ds.assemble_landmarks()


def load_dataset(root: Path):
    ds = Dataset.open(root)
    return ds.manifest, ds.poses, ds.library_weights(), ds.landmarks()


def make_encoder(root: Path) -> None:
    dims = {"full": 6, "upper": 4, "lower": 5}
    torch.manual_seed(0)
    models = {n: enc.ExpressionEncoder(d, 2) for n, d in dims.items()}
    stats = {n: (np.zeros(d, np.float32), np.ones(d, np.float32)) for n, d in dims.items()}
    enc.EncoderBundle(enc.EncoderConfig(2, dims), models, stats, {"loss": [0.5]}).save(
        root / "enc.pt"
    )


def load_encoder(root: Path):
    b = enc.EncoderBundle.load(root / "enc.pt")
    return b.config, {n: m.state_dict() for n, m in b.models.items()}, b.stats, b.extra


def make_motion_model(root: Path) -> None:
    payload = {
        "config": {"preset": "tiny", "regions": ["full"]},
        "iteration": 3,
        "model": {"w": torch.arange(12.0).reshape(3, 4), "b": torch.zeros(3)},
        "rng": {"torch": torch.get_rng_state()[:16]},
        "history": {"total": [1.0, 0.5]},
    }
    checkpoint.save_checkpoint(root / "m.pt", payload, {"iteration": 3, "losses": {}})


def make_solve_inputs(root: Path) -> None:
    rng = np.random.default_rng(1)
    SolveInputs(
        key_names=KEYS,
        halves=["upper", "lower", "lower"],
        take_codes={h: rng.normal(size=(5, 3)).astype(np.float32) for h in HALVES},
        library_codes={h: rng.normal(size=(4, 3)).astype(np.float32) for h in HALVES},
        library_weights=np.eye(4, 3, dtype=np.float32),
        library_names=["a", "b", "c", "d"],
        head_euler=rng.normal(size=(5, 3)).astype(np.float32),
        eye_euler=rng.normal(size=(5, 2, 2)).astype(np.float32),
    ).save(root)


def make_weights(root: Path) -> None:
    weights = np.random.default_rng(2).uniform(0, 1, (6, 3))
    eyes = np.full((6, 2, 2), 2.5)
    export.write_weights_json(root / "w.json", KEYS, weights, 1, 24.0, np.ones((6, 3)), eyes)


def load_weights(root: Path):
    path = root / "w.json"
    return export.read_weights_json(path), export.read_head_euler(path), export.read_eye_euler(path)


def make_keyframes(root: Path) -> None:
    picks = {"lower": keyframes.Pick("a", np.float32([0, 0.5, 0.25]), 2)}
    keyframes.save_keyframes(root / "k.json", KEYS, [keyframes.Keyframe(3, picks)])


def make_detect_partial(root: Path) -> None:
    arrays = {
        "signature": np.array("abc"),
        "examined": np.ones(3, bool),
        "detected": np.array([True, False, True]),
        "landmarks": np.zeros((3, 68, 2), np.float32),
        "boxes": np.zeros((3, 4), np.float32),
        "mesh": np.zeros((0, 478, 3), np.float32),
    }
    fileio.save_npz(
        root / preprocess._PARTIAL, arrays, preprocess._PARTIAL_FORMAT, preprocess._PARTIAL_VERSION
    )


def make_encoder_partial(root: Path) -> None:
    payload = {
        "format": training.PARTIAL_FORMAT,
        "version": training.PARTIAL_VERSION,
        "signature": {"identities": 2, "dims": {"full": 6}},
        "model": {"enc_w.0": torch.ones(1, 6, 4)},
        "optimiser": {"state": {0: {"step": torch.tensor(4.0)}}, "param_groups": []},
        "iteration": 500,
    }
    fileio.save_torch(root / "enc.pt.partial", payload)


# (file damaged, maker, loader, a resume file: set aside rather than refused)
FILES: list[tuple[str, Callable[[Path], None], Callable[[Path], object], bool]] = [
    ("take.json", make_take, load_take, False),
    ("take.npz", make_take, load_take, False),
    ("manifest.json", make_dataset, load_dataset, False),
    ("poses.npy", make_dataset, load_dataset, False),
    ("library.npy", make_dataset, load_dataset, False),
    ("images/01/00001.lm.npz", make_dataset, load_dataset, True),  # rendered again
    ("landmarks.npz", lambda r: make_dataset(r, True), load_dataset, True),  # from sidecars
    ("enc.pt", make_encoder, load_encoder, False),
    ("m.pt", make_motion_model, lambda r: _resume_from(r / "m.pt", "cpu"), True),
    ("m.pt.json", make_motion_model, lambda r: status.read_status(r / "m.pt"), True),
    ("solve_inputs.json", make_solve_inputs, SolveInputs.load, False),
    ("arrays.npz", make_solve_inputs, SolveInputs.load, False),
    ("w.json", make_weights, load_weights, False),
    ("k.json", make_keyframes, lambda r: keyframes.load_keyframes(r / "k.json", KEYS), False),
    (
        preprocess._PARTIAL,
        make_detect_partial,
        lambda r: preprocess._read_partial(r / preprocess._PARTIAL),
        True,
    ),
    (
        "enc.pt.partial",
        make_encoder_partial,
        lambda r: training._read_partial(r / "enc.pt.partial"),
        True,
    ),
]


def damage(data: bytes, rng: np.random.Generator) -> bytes:
    """One to three flipped bytes, or the file cut short (to any length, even zero)."""
    if rng.random() < 0.25:
        return data[: int(rng.integers(0, len(data)))]
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        out[int(rng.integers(0, len(out)))] ^= int(rng.integers(1, 256))
    return bytes(out)


@pytest.mark.parametrize("target, make, load, resume", FILES, ids=[f[0] for f in FILES])
def test_damaged_files_load_identically_or_fail_cleanly(tmp_path, target, make, load, resume):
    good = tmp_path / "good"
    good.mkdir()
    make(good)
    original = canonical(load(good))
    pristine = (good / target).read_bytes()
    rng = np.random.default_rng([13, len(pristine), sum(map(ord, target))])
    outcomes = {"same": 0, "refused": 0, "set aside": 0}
    for case in range(CASES):
        work = tmp_path / f"case{case}"
        shutil.copytree(good, work)
        damaged = work / target
        damaged.write_bytes(damage(pristine, rng))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                result = load(work)
            except FormatError as exc:  # the clean refusal, naming the file
                assert damaged.name in str(exc), str(exc)
                outcomes["refused"] += 1
                continue
            except DatasetError as exc:  # a damaged sidecar: set aside, render again
                assert target.endswith(".lm.npz") and "render-dataset" in str(exc), str(exc)
                assert integrity.damaged_path(damaged).is_file()
                outcomes["set aside"] += 1
                continue
        assert {w.category for w in caught} <= {integrity.DamagedFileWarning}, [
            str(w.message) for w in caught
        ]
        if caught:
            assert resume and damaged.name in str(caught[0].message), target
            assert integrity.damaged_path(damaged).is_file() and not damaged.exists()
            outcomes["set aside"] += 1
            if result is None or target == "landmarks.npz":
                continue
        if result is None:  # a status summary that cannot be read is no summary
            assert target == "m.pt.json"
            outcomes["refused"] += 1
            continue
        assert canonical(result) == original, f"{target}: case {case} loaded something else"
        outcomes["same"] += 1
    # Most damage is caught (a torch file has the most bytes that carry nothing: its
    # records are padded to 64 bytes).
    assert outcomes["same"] < 0.75 * CASES, outcomes
