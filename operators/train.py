"""Train the landmark (motion) model in a background worker (``fpc train-motion``)."""

from __future__ import annotations

import os

import bpy

from ..fpc_addon.jobs import runner as jobs
from ..fpc_addon.jobs.job_operator import JobOperatorMixin
from ..fpc_addon.props.motion import abspath, dataset_path, model_status, take_paths


def train_motion_argv(scene) -> list[str]:
    """The ``fpc train-motion`` arguments for the scene's settings."""
    settings = scene.fpc_motion
    data = dataset_path(scene)
    takes = take_paths(scene)
    has_data = bool(data) and os.path.isfile(os.path.join(data, "manifest.json"))
    if not has_data and not takes:
        raise ValueError(
            "no training frames: render a dataset (Training Data step) or set a Takes folder "
            "that holds preprocessed .fpctake takes"
        )
    out = abspath(settings.model_path)
    if not out:
        raise ValueError("set the Model path where the checkpoint is written")
    argv = [
        "train-motion",
        "--out",
        out,
        "--preset",
        settings.preset,
        "--regions",
        settings.regions,
    ]
    argv += ["--ablation", settings.ablation, "--iterations", str(settings.iterations)]
    argv += ["--device", settings.device]
    if has_data:
        argv += ["--data", data]
    if takes:
        argv += ["--takes", *takes]
    if settings.sample_faces:
        argv += ["--sample-faces", str(settings.sample_faces)]
    if settings.vgg_weights:
        argv += ["--vgg-weights", abspath(settings.vgg_weights)]
    return argv


class FPC_OT_train_motion(JobOperatorMixin, bpy.types.Operator):
    """Train (or resume) the landmark model on renders and takes in the background"""

    bl_idname = "fpc.train_motion"
    bl_label = "Train Landmark Model"
    bl_options = {"REGISTER"}

    job_kind = "train_motion"
    job_label = "Train landmark model"

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "fpc_motion", None) is not None and cls.job_poll()

    def job_argv(self, context) -> list[str]:
        return train_motion_argv(context.scene)

    @classmethod
    def job_finished(cls, scene, job: jobs.Job) -> str:
        status = model_status(scene.fpc_motion.model_path)
        if status is None:
            raise RuntimeError(f"{scene.fpc_motion.model_path}: no model summary was written")
        rec = status.get("losses", {}).get("reconstruction")
        text = f"landmark model: {status['iteration']} iterations"
        if rec is not None:
            text += f", reconstruction loss {rec:.4f}"
        return text


CLASSES = (FPC_OT_train_motion,)
