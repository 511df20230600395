"""Train the expression encoders in a background worker (``fpc train-expression``)."""

from __future__ import annotations

import os

import bpy

from ..fpc_addon.jobs import runner as jobs
from ..fpc_addon.jobs.job_operator import JobOperatorMixin
from ..fpc_addon.props.motion import abspath, dataset_path


def train_expression_argv(scene) -> list[str]:
    """The ``fpc train-expression`` arguments for the scene's settings.

    Features are the dataset's exact landmarks, or the landmark model's keypoints when the
    Solve panel's *Use Landmark Model* is on (the Motion Model panel's checkpoint); then
    *Learn the Take's Actor* adds the Solve panel's take as an actor (Sec. 5.3).
    """
    data = dataset_path(scene)
    if not data or not os.path.isfile(os.path.join(data, "manifest.json")):
        raise ValueError(
            f"{data or 'no dataset folder'}: no rendered dataset; render one in the Training "
            "Data panel first"
        )
    out = abspath(scene.fpc_solve.encoder_path)
    if not out:
        raise ValueError("set the Encoder path where the expression encoder is written")
    argv = ["train-expression", "--data", data, "--out", out]
    if scene.fpc_solve.use_motion_model:
        model = abspath(scene.fpc_motion.model_path)
        if not model or not os.path.isfile(model):
            raise ValueError(
                f"{model or 'no model path'}: no landmark model; train one in the Motion Model "
                "panel or turn off Use Landmark Model"
            )
        argv += ["--features", "motion", model]
        take = abspath(scene.fpc_solve.take_path).rstrip("/\\")
        if scene.fpc_solve.learn_take_actor and take:
            if not os.path.isfile(os.path.join(take, "take.json")):
                raise ValueError(
                    f"{take}: not a preprocessed take; preprocess it in the Take panel, clear "
                    "the Take path or turn off Learn the Take's Actor"
                )
            argv += ["--actor-takes", take]
    return argv


class FPC_OT_train_expression(JobOperatorMixin, bpy.types.Operator):
    """Train the full, upper and lower expression encoders on the rendered dataset in the background"""

    bl_idname = "fpc.train_expression"
    bl_label = "Train Expression Encoder"
    bl_options = {"REGISTER"}

    job_kind = "train_expression"
    job_label = "Train expression encoder"

    overwrite: bpy.props.BoolProperty(options={"HIDDEN", "SKIP_SAVE"})

    @classmethod
    def poll(cls, context):
        scene = context.scene
        if getattr(scene, "fpc_solve", None) is None or getattr(scene, "fpc_motion", None) is None:
            return False
        return cls.job_poll()

    def invoke(self, context, event):
        out = abspath(context.scene.fpc_solve.encoder_path)
        if out and os.path.isfile(out):  # the CLI replaces it only with --overwrite
            self.overwrite = True
            return context.window_manager.invoke_confirm(
                self, event, title="Replace the encoder?", message=f"{out} exists", icon="WARNING"
            )
        return self.execute(context)

    def job_argv(self, context) -> list[str]:
        return train_expression_argv(context.scene) + (
            ["--overwrite"] if getattr(self, "overwrite", False) else []
        )

    @classmethod
    def job_finished(cls, scene, job: jobs.Job) -> str:
        path = abspath(scene.fpc_solve.encoder_path)
        if not os.path.isfile(path):
            raise RuntimeError(f"{path}: the encoder was not written")
        return f"expression encoder written to {path}"


CLASSES = (FPC_OT_train_expression,)
