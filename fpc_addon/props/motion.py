"""Scene settings of the landmark-model step, stored as ``bpy.types.Scene.fpc_motion``,
and what the panel shows of the disk: the takes found and the trained model's status
(read from ``MODEL.json``, no torch), both cached (:mod:`.ui_cache`)."""

from __future__ import annotations

import os
from pathlib import Path

import bpy

from ...core.motion.config import CPU_ITERATIONS
from ...core.motion.status import read_status
from . import ui_cache

TAKE_SUFFIX = ".fpctake"


class FPC_PG_motion(bpy.types.PropertyGroup):
    """Inputs, output and options of ``fpc train-motion``."""

    dataset_dir: bpy.props.StringProperty(
        name="Dataset",
        description="Rendered training-data folder; empty: the Training Data step's output folder",
        default="",
        subtype="DIR_PATH",
    )
    takes_dir: bpy.props.StringProperty(
        name="Takes",
        description="Folder whose .fpctake takes are used as recorded training frames (empty: none)",
        default="//",
        subtype="DIR_PATH",
    )
    sample_faces: bpy.props.IntProperty(
        name="Sample Faces",
        description=(
            "Also train on this many sample-head faces (rendered once beside the model, about "
            "2 minutes for 15), so the keypoints generalise to faces unlike your rigs; 0: none"
        ),
        default=15,
        min=0,
        max=64,
    )
    model_path: bpy.props.StringProperty(
        name="Model",
        description="Checkpoint to write and resume (a MODEL.json summary is written beside it)",
        default="//fpc_motion.pt",
        subtype="FILE_PATH",
    )
    preset: bpy.props.EnumProperty(
        name="Preset",
        items=(
            ("cpu", "CPU", "64 px, narrow networks: a useful model in about 30 minutes on 2 cores"),
            ("paper", "Paper", "256 px, FOMM vox-256 sizes (needs a GPU)"),
        ),
        default="cpu",
    )
    regions: bpy.props.EnumProperty(
        name="Regions",
        items=(
            ("all", "Four Regions", "Full face, mouth and both eye-and-brow models (Sec. 4.2)"),
            ("full", "Full Face", "Only the full-face model (faster)"),
        ),
        default="all",
    )
    ablation: bpy.props.EnumProperty(
        name="Ablation",
        items=(
            ("none", "None", "The paper's model"),
            ("no-seg", "No Segmentation", "One model for the whole face (72 keypoints)"),
            ("no-extra", "No Extra Losses", "Without L_bg, L_dist and L_reg"),
            ("fomm", "Original FOMM", "10 keypoints, unmasked loss, no extra losses"),
        ),
        default="none",
    )
    iterations: bpy.props.IntProperty(
        name="Iterations",
        description="Total training steps (resuming continues up to this number)",
        default=CPU_ITERATIONS,
        min=1,
        soft_max=200000,
    )
    vgg_weights: bpy.props.StringProperty(
        name="VGG19 Weights",
        description="Optional local torchvision VGG19 state dict for the perceptual loss",
        default="",
        subtype="FILE_PATH",
    )
    device: bpy.props.EnumProperty(
        name="Device",
        items=(
            ("auto", "Auto", "CUDA, then Apple MPS, then CPU"),
            ("cpu", "CPU", ""),
            ("cuda", "CUDA", ""),
            ("mps", "MPS", ""),
        ),
        default="auto",
    )


def abspath(path: str) -> str:
    """A Blender path (``//`` relative to the .blend) as an absolute path ('' stays '')."""
    return bpy.path.abspath(path) if path else ""


def dataset_path(scene) -> str:
    """The motion step's dataset, else the Training Data step's output folder."""
    settings = scene.fpc_motion
    if settings.dataset_dir:
        return abspath(settings.dataset_dir)
    other = getattr(scene, "fpc_dataset", None)
    return abspath(other.output_dir) if other is not None and other.output_dir else ""


def take_paths(scene) -> list[str]:
    """Every ``*.fpctake`` folder in the Takes folder plus the Take step's take, sorted."""
    found = set()
    folder = abspath(scene.fpc_motion.takes_dir)
    if folder and os.path.isdir(folder):
        found |= {str(p) for p in Path(folder).iterdir() if p.suffix == TAKE_SUFFIX and p.is_dir()}
    take = getattr(scene, "fpc_take", None)
    current = abspath(getattr(take, "take_path", "")) if take is not None else ""
    if current and os.path.isfile(os.path.join(current, "take.json")):
        found.add(str(Path(current)))
    return sorted(found)


def take_count(scene) -> int:
    """``len(take_paths(scene))``, cached per folder for the panel."""
    take = getattr(scene, "fpc_take", None)
    key = (abspath(scene.fpc_motion.takes_dir), getattr(take, "take_path", ""))
    return ui_cache.cached("motion_takes", key, lambda: len(take_paths(scene)))


def model_status(model_path: str) -> dict | None:
    """Summary of a trained model (preset, iteration, losses), cached per path until a
    job ends or the file changes."""
    path = abspath(model_path)
    if not path:
        return None
    return ui_cache.cached("model_status", path, lambda: read_status(path))


CLASSES = (FPC_PG_motion,)


def register_properties() -> None:
    bpy.types.Scene.fpc_motion = bpy.props.PointerProperty(type=FPC_PG_motion)


def unregister_properties() -> None:
    del bpy.types.Scene.fpc_motion
