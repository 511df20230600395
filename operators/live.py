"""Live capture: Start, Calibrate Neutral, Record and Stop.

The camera and the solve run in the worker (``fpc live --stream``,
:class:`fpc_addon.jobs.live_session.LiveSession`); the jobs' timer applies each new frame
to the target's shape keys and the Capture panel's head and eye targets. Record saves the
raw video as a take (it becomes the Capture panel's video) and the live keys as a new
action when it stops, filtered forward and back over the recording as the offline
capture's are (the viewport shows them causally filtered, a frame or so behind the face);
the rig's own actions and values are kept (the values it had come back on Stop when
nothing was recorded).
"""

from __future__ import annotations

import time
from pathlib import Path

import bpy
import numpy as np

from .. import api
from ..core.pipeline.live import eye_turns, lag_free_weights, on_every_frame
from ..core.solve.gaze import eye_euler_rows
from ..core.take.video import video_exists
from ..fpc_addon.bpy_io.head import TurnFrame
from ..fpc_addon.jobs import registry
from ..fpc_addon.jobs import runner as jobs
from ..fpc_addon.jobs.live_session import LiveSession
from ..fpc_addon.polls import allowed_unless
from ..fpc_addon.prefs import get_prefs
from ..fpc_addon.props import capture as props_capture
from .capture import FPC_OT_capture_video, capture_argv

KIND = "live"


def live_argv(scene, blend_path: str) -> list[str]:
    """The ``fpc live`` command of the scene's Live settings and the saved file."""
    s = scene.fpc_live
    argv = ["live", "--blend", blend_path, "--target", scene.fpc_rig.target.name]
    argv += ["--poses", scene.fpc_rig.pose_library_spec()]
    argv += ["--cache", str(props_capture.work_folder(scene))]
    if s.source == "CAMERA":
        argv += ["--camera", str(s.camera), "--width", str(s.width), "--height", str(s.height)]
    else:
        video = bpy.path.abspath(s.video)
        if not video_exists(video):
            raise ValueError(f"{video}: video not found; choose the Live panel's video")
        argv += ["--video", video, "--realtime"]
    take = getattr(scene, "fpc_take", None)
    if take is not None:
        argv += ["--face", take.face_choice()]
    return argv + ([] if scene.fpc_capture.gaze else ["--no-gaze"])


class _Driver:
    """What a session changes in the file, and how it gives it back: the target's shape-key
    values and the head and eye targets' rotations as they were at Start. The head and
    eyes turn from their Start pose, in the axes they had then (:class:`TurnFrame`), so
    that an eye bone's turn rides on the head's as in a recording's action."""

    def __init__(self, target, head: str, eyes: tuple[str, str] = ("", "")) -> None:
        self.target_name, self.head = target.name, head
        self.left_eye, self.right_eye = eyes
        blocks = target.data.shape_keys.key_blocks
        self.values = {b.name: b.value for b in blocks}
        options = (("--head-target", head), ("--left-eye-target", self.left_eye),
                   ("--right-eye-target", self.right_eye))  # fmt: skip
        self.turns = {option: TurnFrame(name, option) for option, name in options if name}
        self.recordings: list[str] = []
        self.said = ""  # what the last recording's action was

    def apply(self, frame: dict, keys: list[str]) -> None:
        """Show one worker frame on the rig (and the head and eyes)."""
        target = bpy.data.objects.get(self.target_name)
        if target is None or target.data.shape_keys is None:
            return
        blocks = target.data.shape_keys.key_blocks
        for name, value in zip(keys, frame["w"], strict=False):
            block = blocks.get(name)
            if block is not None:
                block.value = value
        turns = {"--head-target": np.array(frame["head"], np.float64)}
        if frame.get("gaze") is not None:
            eyes = eye_euler_rows(np.array([frame["gaze"]]))[0]  # (right, left; yaw, pitch)
            for option, eye in (("--right-eye-target", 0), ("--left-eye-target", 1)):
                turns[option] = np.array([*eyes[eye], 0.0])  # an eye does not roll
        for option, frame_of in list(self.turns.items()):
            if option in turns:
                try:
                    frame_of.turn(turns[option])
                except ReferenceError:  # deleted during the session: nothing to turn
                    del self.turns[option]

    def restore(self) -> None:
        """Put back the values the rig, head and eyes had at Start."""
        target = bpy.data.objects.get(self.target_name)
        if target is not None and target.data.shape_keys is not None:
            for block in target.data.shape_keys.key_blocks:
                if block.name in self.values:
                    block.value = self.values[block.name]
        for frame_of in self.turns.values():
            try:
                frame_of.restore()
            except ReferenceError:
                pass


def frames_to_result(
    frames: list[dict], keys: list[str], fps: float, name: str, start: int, span=None
):
    """A :class:`fpc.api.CaptureResult` of recorded worker frames: one row per source frame
    of ``span`` (first, last; default the frames' own), frames the solve dropped
    interpolated (the ends held). The weights are the frames' own before the filters
    (``raw``), filtered forward and back (:func:`core.pipeline.live.lag_free_weights`);
    frames without them keep the weights as shown (``w``)."""
    index = np.array([f["i"] for f in frames], np.float64)
    shown = np.array([f["w"] for f in frames], np.float32)
    segments = np.array([f.get("seg", 0) for f in frames])
    weights = lag_free_weights(shown, [f.get("raw") for f in frames], segments, fps, list(keys))
    head = np.array([f["head"] for f in frames], np.float32)
    first, last = span if span is not None else (int(index[0]), int(index[-1]))
    gaze, raw_gaze = ([f.get(k) for f in frames] for k in ("gaze", "rawgaze"))
    eyes = eye_turns(index, gaze, raw_gaze, segments, fps, (first, last))
    return api.CaptureResult(
        list(keys), on_every_frame(index, weights, first, last), float(fps), int(start),
        on_every_frame(index, head, first, last), name, eye_euler=eyes,
    )  # fmt: skip


def _session() -> LiveSession | None:
    entry = registry.JOBS.get(KIND)
    return entry.task if entry is not None else None


def _recording_done(
    session: LiveSession, driver: _Driver, frames, path: str, first, last, fps: float
):
    """A finished recording (the worker closed its video, written at ``fps``): its frames
    as a new action on the target at that rate, the video as the Capture panel's take;
    the message is shown."""
    scene = bpy.context.scene
    target = bpy.data.objects.get(driver.target_name)
    if target is None or scene is None:
        registry.set_message("WARNING", "the target rig is gone: the live keys were not written")
        return
    result = frames_to_result(frames, session.keys, fps, Path(path).stem, scene.frame_start,
                              (first, last))  # fmt: skip
    eyes = (driver.left_eye or None, driver.right_eye or None)
    if result.eye_euler is None:  # no iris on the rest face: the eyes are not keyed
        eyes = (None, None)
    action = api.apply(result, target, driver.head or None, *eyes)
    driver.recordings.append(path)
    scene.fpc_capture.video = path  # the take: Capture Video works on it
    driver.said = (
        f"action {action.name!r} on {target.name}: {result.frame_count} frames; the video "
        f"{Path(path).name} is the Capture panel's video"
    )
    registry.set_message("INFO", driver.said)
    if bpy.ops.ed.undo_push.poll():
        bpy.ops.ed.undo_push(message="Live recording")


def _finish(scene, session: LiveSession, driver: _Driver) -> str:
    """After the worker ended (its recordings written): the rig's values back when nothing
    was recorded, and the offline capture of the last recording when asked."""
    problems = [n[len("error: ") :] for n in session.notes if n.startswith("error: ")]
    stopped = f"{problems[-1]}; " if problems else ""  # a camera unplugged, say
    if not driver.recordings:
        driver.restore()
        return f"{stopped}nothing was recorded; the rig is as it was"
    text = stopped + driver.said
    if scene.fpc_live.capture_after and not registry.is_running("capture"):
        recording = driver.recordings[-1]
        if Path(recording).is_file() and bpy.data.is_saved:
            scene.fpc_capture.video = recording
            job = jobs.Job("Capture video", capture_argv(scene, bpy.data.filepath),
                           preferred=get_prefs(bpy.context).worker_python)  # fmt: skip
            job.start()
            registry.start("capture", job, scene,
                           on_finished=lambda sc: FPC_OT_capture_video.job_finished(sc, job),
                           undo=True)  # fmt: skip
            text += f"; capturing {Path(recording).name} offline"
    return text


class FPC_OT_live_start(bpy.types.Operator):
    """Drive the target rig from a camera (or a video played as one) in the viewport. Hold
    a neutral face for the first second: it calibrates the actor's rest face"""

    bl_idname = "fpc.live_start"
    bl_label = "Start Live"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        rig = getattr(context.scene, "fpc_rig", None)
        if rig is None or rig.target is None or rig.target.data.shape_keys is None:
            cls.poll_message_set("Set the Rig panel's target (a mesh with shape keys)")
            return False
        return allowed_unless(cls, registry.is_running(KIND), "Live capture is running")

    def execute(self, context):
        scene = context.scene
        if not bpy.data.is_saved:
            self.report({"ERROR"}, "save the .blend first: the worker reads the rig from the file")
            return {"CANCELLED"}
        s = scene.fpc_capture
        head, eyes = props_capture.head_target_name(s), props_capture.eye_target_names(s)
        try:
            argv = live_argv(scene, bpy.data.filepath)
            api.check_rotation_targets(head, *eyes, gaze=s.gaze)
            driver = _Driver(scene.fpc_rig.target, head, eyes)
        except (ValueError, RuntimeError) as exc:  # RigError and FPCError are ValueErrors
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        session = LiveSession(argv, driver.apply, preferred=get_prefs(context).worker_python)
        session.on_recording = lambda *done: _recording_done(session, driver, *done)
        session.start()
        entry = registry.start(KIND, session, scene,
                               on_finished=lambda sc: _finish(sc, session, driver))  # fmt: skip
        note = " (the file has unsaved changes: the worker reads the saved rig)"
        started = "Live capture started: hold a neutral face" + (note if bpy.data.is_dirty else "")
        return registry.operator_result(entry, self.report, started)


class _LiveCommand:
    @classmethod
    def poll(cls, context):
        return allowed_unless(cls, _session() is None, "Live capture is not running")


class FPC_OT_live_calibrate(_LiveCommand, bpy.types.Operator):
    """Measure the actor's neutral face again: hold it still for a second"""

    bl_idname = "fpc.live_calibrate"
    bl_label = "Calibrate Neutral"

    def execute(self, context):
        if not _session().calibrate():
            self.report({"WARNING"}, "the live worker is not running")
            return {"CANCELLED"}
        self.report({"INFO"}, "calibrating: hold a neutral face for a second")
        return {"FINISHED"}


class FPC_OT_live_record(_LiveCommand, bpy.types.Operator):
    """Record: save the raw video as a take and the live keys as a new action (press again
    to stop)"""

    bl_idname = "fpc.live_record"
    bl_label = "Record"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        session = _session()
        if session.recording:
            session.stop_recording()
            self.report({"INFO"}, "recording stopped: its action follows once the video is closed")
            return {"FINISHED"}
        folder = props_capture.work_folder(context.scene) / "live"
        path = folder / f"{Path(bpy.data.filepath).stem}_{time.strftime('%Y%m%d-%H%M%S')}.mp4"
        if not session.start_recording(str(path)):
            self.report({"WARNING"}, "the live worker is not running")
            return {"CANCELLED"}
        self.report({"INFO"}, f"recording to {path}")
        return {"FINISHED"}


class FPC_OT_live_stop(_LiveCommand, bpy.types.Operator):
    """Stop live capture (a recording in progress becomes its action)"""

    bl_idname = "fpc.live_stop"
    bl_label = "Stop Live"

    def execute(self, context):
        _session().request_stop()
        self.report({"INFO"}, "stopping live capture")
        return {"FINISHED"}


CLASSES = (FPC_OT_live_start, FPC_OT_live_calibrate, FPC_OT_live_record, FPC_OT_live_stop)
