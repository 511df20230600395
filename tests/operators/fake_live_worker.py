"""A stand-in for ``fpc live --stream`` in the Live panel's tests (no camera, no torch).

``python fake_live_worker.py live ... --target NAME ... --stream`` prints the rig's keys
(``--keys a,b,c`` after the fpc arguments), then a frame every 10 ms whose weights ramp
with the frame index (key j of frame i: ``(i % 50) / 50 * (j + 1) / len(keys)``), as do
the eyes' (eyeLookInRight and eyeLookOutLeft: both eyes turn to the actor's left), and
follows the commands on stdin: ``record PATH`` starts a "video" (a JSON list of frame
indices, written to PATH at ``record-stop`` or the end, then announced), ``calibrate``
and ``stop``. ``--unplug-after N``: the camera stops delivering at frame N.
"""

from __future__ import annotations

import json
import os
import queue
import sys
import threading
import time

FRAME, RIG, NOTE, STATS = "FPC-LIVE ", "FPC-LIVE-RIG ", "FPC-LIVE-NOTE ", "FPC-LIVE-STATS "
RECORDED = "FPC-LIVE-RECORDED "


def emit(prefix: str, payload: dict) -> None:
    sys.stdout.write(prefix + json.dumps(payload) + "\n")
    sys.stdout.flush()


def main() -> int:
    argv = sys.argv[1:]
    keys = argv[argv.index("--keys") + 1].split(",")
    unplug = int(argv[argv.index("--unplug-after") + 1]) if "--unplug-after" in argv else -1
    commands: queue.Queue = queue.Queue()

    def read() -> None:
        for line in sys.stdin:
            commands.put(line.strip())
        commands.put("stop")

    threading.Thread(target=read, daemon=True).start()
    emit(RIG, {"keys": keys, "fps": 25.0})
    recording, frames, state = None, [], "calibrating"
    i = 0

    def finish(path: str) -> None:
        with open(path, "w") as handle:
            handle.write(json.dumps(frames))
        emit(
            RECORDED, {"path": path, "frames": len(frames), "first": frames[0], "last": frames[-1]}
        )

    while True:
        while not commands.empty():
            word, _, rest = commands.get().partition(" ")
            if word == "stop":
                if recording and frames:
                    finish(recording)
                return 0
            if word == "calibrate":
                state = "calibrating"
                emit(NOTE, {"text": "calibrating"})
            if word == "record":
                recording, frames = rest, []
                os.makedirs(os.path.dirname(rest), exist_ok=True)
            if word == "record-stop" and recording:
                finish(recording)
                recording = None
        if i == unplug:  # the camera stops: the recording so far is kept, the worker ends
            emit(NOTE, {"text": "error: camera 0 stopped delivering frames (unplugged?)"})
            if recording and frames:
                finish(recording)
            return 0
        w = [(i % 50) / 50 * (j + 1) / len(keys) for j in range(len(keys))]
        if recording:
            frames.append(i)
        look = (i % 50) / 50  # both eyes turn to the actor's left (eyeLookOut/InLeft, ...)
        gaze = [0.0, look, look, 0.0, 0.0, 0.0, 0.0, 0.0]
        emit(FRAME, {"i": i, "t": time.monotonic(), "w": w, "head": [i * 0.1, 0.0, 0.0],
                     "gaze": gaze, "state": state, "found": True,
                     "rec": bool(recording)})  # fmt: skip
        if i == 5:
            state = "tracking"
        if i % 25 == 0:
            emit(STATS, {"fps": 25.0, "dropped": 0, "solved": i + 1})
        i += 1
        time.sleep(0.01)


if __name__ == "__main__":
    sys.exit(main())
