"""Solve settings and keyframes of a take (``bpy.types.Scene.fpc_solve``), the solve's
runtime state, the proposal thumbnails and the live-preview frame handler.

Saved in the .blend: paths (encoder, take, solve-inputs folder), the keyframe list (take
frame + library pose index per half), sigma/smoothing. Not saved (:data:`STATE`, reset
by every file load): the solve inputs read from the folder, the solved weights, the
preview icons. Solved weights are bound to what they were solved from (the scene, its
target rig, the inputs folder, the keyframes and the solve settings,
:func:`solve_fingerprint`): after an undo or a change of any of these they are stale,
so the preview does not show them and Apply/Export are off until the next solve; an
undo back to the solved keyframes makes them current again.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np
from bpy.app.handlers import persistent
from bpy.utils import previews

from ...core.solve.inputs import SolveInputs
from ...core.solve.keyframes import Keyframe, Pick, take_proposals


@dataclass
class SolveState:
    """What the UI computed this session (never written to the .blend)."""

    inputs: SolveInputs | None = None
    inputs_dir: str = ""
    weights: np.ndarray | None = None  # (T, m) solved weights
    solved_for: tuple | None = None  # solve_fingerprint() of the weights
    previews: object = None  # bpy.utils.previews collection
    icons: dict[int, int] = field(default_factory=dict)  # library index -> icon_id
    proposal_key: tuple = ()
    proposals: list[int] = field(default_factory=list)


STATE = SolveState()


def reset() -> None:
    """Forget everything of :data:`STATE` (a file load: it belonged to the old file)."""
    if STATE.previews is not None:
        previews.remove(STATE.previews)
    STATE.__init__()


def inputs_folder(settings) -> Path:
    """Absolute solve-inputs folder (``//`` paths are relative to the .blend)."""
    return Path(bpy.path.abspath(settings.inputs_dir or "//fpc_solve"))


def load_inputs(settings) -> SolveInputs:
    """(Re)load the solve inputs of ``settings`` and their thumbnails into preview icons
    (reads the folder: for operators and handlers, never for draw() or poll())."""
    folder = inputs_folder(settings)
    inputs = SolveInputs.load(folder)
    STATE.inputs, STATE.inputs_dir = inputs, str(folder)
    STATE.weights = STATE.solved_for = None
    STATE.proposal_key, STATE.proposals = (), []
    _load_icons(folder, inputs)
    return inputs


def load_inputs_quietly(settings) -> SolveInputs | None:
    """:func:`load_inputs` if the folder holds a solve cache; None if not or if it is
    unreadable (the Reload button then says why)."""
    if not (inputs_folder(settings) / "solve_inputs.json").is_file():
        return None
    try:
        return load_inputs(settings)
    except (OSError, ValueError):
        return None


def current_inputs(settings) -> SolveInputs | None:
    """The loaded inputs if they belong to ``settings``' folder (no disk access: they
    are loaded by Encode Take, Reload Cache, a file load or a change of the folder)."""
    if STATE.inputs is not None and STATE.inputs_dir == str(inputs_folder(settings)):
        return STATE.inputs
    return None


def _load_icons(folder: Path, inputs: SolveInputs) -> None:
    if STATE.previews is not None:
        previews.remove(STATE.previews)
    STATE.previews = previews.new()
    STATE.icons = {}
    for j, rel in enumerate(inputs.thumbnails):
        path = folder / rel
        if rel and path.is_file():
            STATE.icons[j] = STATE.previews.load(f"fpc_pose_{j}", str(path), "IMAGE").icon_id


def solve_fingerprint(scene) -> tuple:
    """What solved weights depend on: the scene, the target rig, the inputs folder, the
    keyframes (frame and picks), the method and the GP's settings."""
    s = scene.fpc_solve
    rig = getattr(scene, "fpc_rig", None)
    target = rig.target if rig is not None else None
    return (
        scene.session_uid,
        target.session_uid if target is not None else None,
        str(inputs_folder(s)),
        tuple((int(k.frame), int(k.upper_pose), int(k.lower_pose)) for k in s.keyframes),
        s.method,
        # only the GP solve reads these
        (s.sigma_upper, s.sigma_lower, s.smoothing) if s.method == "GP" else (),
    )


def set_solution(scene, inputs: SolveInputs, weights: np.ndarray) -> None:
    """Keep ``weights`` (T, m) as the solve of ``scene``'s current keyframes and settings."""
    STATE.inputs, STATE.weights = inputs, weights
    STATE.solved_for = solve_fingerprint(scene)


def solved_weights(scene) -> np.ndarray | None:
    """The solved weights (T, m) if they are the solve of ``scene`` as it is now (same
    rig, inputs, keyframes and settings), else None."""
    if STATE.weights is None or not hasattr(scene, "fpc_solve"):
        return None
    if STATE.solved_for != solve_fingerprint(scene):
        return None
    return STATE.weights


def stale_reason(scene) -> str:
    """Why there are no current solved weights for ``scene`` (for poll messages)."""
    if STATE.weights is None:
        return "Solve the take first"
    return "The keyframes or solve settings changed since the last solve: Solve again"


def keyframes_from_settings(settings, inputs: SolveInputs) -> list[Keyframe]:
    """The UI keyframe list as core keyframes (picks from the library weights)."""
    out = []
    for item in settings.keyframes:
        picks = {}
        for half, index in (("upper", item.upper_pose), ("lower", item.lower_pose)):
            if 0 <= index < len(inputs.library_names):
                picks[half] = Pick(
                    inputs.library_names[index], inputs.library_weights[index], index
                )
        if picks:
            out.append(Keyframe(int(item.frame), picks))
    return out


def set_keyframes(settings, keyframes: list[Keyframe]) -> None:
    """Replace the UI keyframe list."""
    settings.keyframes.clear()
    for kf in sorted(keyframes, key=lambda k: k.frame):
        item = settings.keyframes.add()
        item.frame = kf.frame
        item.upper_pose = kf.picks["upper"].index if "upper" in kf.picks else -1
        item.lower_pose = kf.picks["lower"].index if "lower" in kf.picks else -1
    settings.active_keyframe = 0


def take_frame(scene, inputs: SolveInputs) -> int:
    """The take frame (0-based) shown at the scene's current frame, clamped to the take."""
    return int(np.clip(scene.frame_current - inputs.frame_start, 0, inputs.frame_count - 1))


def active_proposals(settings, half: str, count: int = 6) -> list[int]:
    """Library indices proposed for the active keyframe's ``half`` (cached per frame)."""
    inputs = current_inputs(settings)
    if inputs is None or not settings.keyframes:
        return []
    item = settings.keyframes[min(settings.active_keyframe, len(settings.keyframes) - 1)]
    frame = min(int(item.frame), inputs.frame_count - 1)
    cache_key = (STATE.inputs_dir, frame, half, count)
    if STATE.proposal_key != cache_key:
        found = take_proposals(inputs, frame, count)
        STATE.proposal_key, STATE.proposals = cache_key, found[half]
    return list(STATE.proposals)


def apply_preview(scene) -> None:
    """Set the target rig's shape keys from the solved weights at the current frame, if
    they are the current solve of this scene (:func:`solved_weights`)."""
    settings = getattr(scene, "fpc_solve", None)
    if settings is None or not settings.live_preview:
        return
    weights, inputs = solved_weights(scene), STATE.inputs
    if weights is None or inputs is None:
        return
    target = scene.fpc_rig.target
    keys = target.data.shape_keys if target is not None else None
    if keys is None:
        return
    t = scene.frame_current - inputs.frame_start
    if not 0 <= t < len(weights):
        return
    blocks = keys.key_blocks
    for name, value in zip(inputs.key_names, weights[t], strict=True):
        block = blocks.get(name)
        if block is not None:
            block.value = float(value)


@persistent
def _on_frame_change(scene, depsgraph=None) -> None:
    if hasattr(scene, "fpc_solve"):
        apply_preview(scene)


def _preview_toggled(self, context) -> None:
    apply_preview(context.scene)


def _inputs_dir_changed(self, context) -> None:
    if STATE.inputs_dir != str(inputs_folder(self)):
        load_inputs_quietly(self)


class FPC_PG_keyframe(bpy.types.PropertyGroup):
    """A keyframe: a take frame and the library pose picked for each half (-1: none)."""

    frame: bpy.props.IntProperty(
        name="Take Frame", min=0, description="Frame in the take (0-based)"
    )
    upper_pose: bpy.props.IntProperty(name="Upper Pose", default=-1, min=-1)
    lower_pose: bpy.props.IntProperty(name="Lower Pose", default=-1, min=-1)


class FPC_PG_solve(bpy.types.PropertyGroup):
    """Inputs, keyframes and settings of the solve."""

    encoder_path: bpy.props.StringProperty(
        name="Encoder", subtype="FILE_PATH", description="Expression encoder (fpc train-expression)"
    )
    take_path: bpy.props.StringProperty(
        name="Take", subtype="DIR_PATH", description="Preprocessed take folder (.fpctake)"
    )
    use_motion_model: bpy.props.BoolProperty(
        name="Use Landmark Model",
        default=False,
        description=(
            "Train the encoder on the landmark model's keypoints (Motion Model panel) instead "
            "of the dataset's exact landmarks"
        ),
    )
    learn_take_actor: bpy.props.BoolProperty(
        name="Learn the Take's Actor",
        default=True,
        description=(
            "With the landmark model, the take's actor joins encoder training wearing the "
            "dataset's expressions by style transfer (Sec. 5.3), so the encoder has seen "
            "this face"
        ),
    )
    rest_frame: bpy.props.IntProperty(
        name="Rest Frame",
        default=-1,
        min=-1,
        description=(
            "Take frame (0 = first) where the actor holds a neutral face; -1 uses the "
            "take's median face"
        ),
    )
    inputs_dir: bpy.props.StringProperty(
        name="Solve Cache",
        subtype="DIR_PATH",
        default="//fpc_solve",
        description="Folder for the take's codes and the library thumbnails",
        update=_inputs_dir_changed,
    )
    keyframes: bpy.props.CollectionProperty(type=FPC_PG_keyframe)
    active_keyframe: bpy.props.IntProperty(name="Active Keyframe", default=0, min=0)
    proposal_half: bpy.props.EnumProperty(
        name="Half",
        items=(("upper", "Upper", "Brows and eyes"), ("lower", "Lower", "Jaw and mouth")),
        default="lower",
    )
    suggest_method: bpy.props.EnumProperty(
        name="Suggest",
        items=(
            ("UNIFORM", "Every Second", "About one keyframe per second"),
            ("SPREAD", "Spread", "Latent farthest-point: fewer keyframes covering the take"),
        ),
        default="UNIFORM",
    )
    per_second: bpy.props.FloatProperty(name="Per Second", default=1.0, min=0.05, max=24.0)
    method: bpy.props.EnumProperty(
        name="Method",
        items=(
            (
                "DENSE",
                "Every Frame",
                "Each frame from its nearest examples and a landmark fit; "
                "keyframes you add override it nearby",
            ),
            (
                "GP",
                "Keyframes",
                "The paper's workflow: picked keyframes, a Gaussian process between",
            ),
        ),
        default="DENSE",
    )
    sigma_upper: bpy.props.FloatProperty(
        name="Sigma Upper", default=0.0, min=0.0, description="GP kernel width (0: automatic)"
    )
    sigma_lower: bpy.props.FloatProperty(
        name="Sigma Lower", default=0.0, min=0.0, description="GP kernel width (0: automatic)"
    )
    smoothing: bpy.props.FloatProperty(
        name="Smoothing", default=0.0, min=0.0, max=24.0, description="Temporal sigma in frames"
    )
    live_preview: bpy.props.BoolProperty(
        name="Live Preview",
        default=True,
        description="Show the solved weights on the target rig while scrubbing",
        update=_preview_toggled,
    )


CLASSES = (FPC_PG_keyframe, FPC_PG_solve)


def register_properties() -> None:
    bpy.types.Scene.fpc_solve = bpy.props.PointerProperty(type=FPC_PG_solve)
    if _on_frame_change not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(_on_frame_change)


def unregister_properties() -> None:
    if _on_frame_change in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(_on_frame_change)
    reset()
    del bpy.types.Scene.fpc_solve
