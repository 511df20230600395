"""`fpc preprocess` on several takes at once (a render farm or a shell loop with `&`):
every process writes only inside its own take folder, so the takes come out as they do
one at a time."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
from synthetic_media import preprocess_haar, write_take_video


def test_takes_preprocessed_in_parallel_equal_sequential_runs(tmp_path):
    videos = []
    for k in range(3):
        video = tmp_path / f"clip{k}.avi"
        write_take_video(video, frames=10 + 2 * k, blank=(3,))
        videos.append(video)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "fpc.fpc_addon.cli",
                "preprocess",
                "--detector",
                "haar",
                "--video",
                str(v),
                "--out",
                str(tmp_path / "parallel" / f"{v.stem}.fpctake"),
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )  # fmt: skip
        for v in videos
    ]
    for proc in procs:
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, out
    for v in videos:
        alone = preprocess_haar(v, tmp_path / "sequential" / f"{v.stem}.fpctake")
        folder = tmp_path / "parallel" / f"{v.stem}.fpctake"
        assert sorted(p.name for p in folder.iterdir()) == ["take.json", "take.npz"]
        with np.load(folder / "take.npz") as a, np.load(alone.folder / "take.npz") as b:
            assert sorted(a.files) == sorted(b.files)
            for name in a.files:
                np.testing.assert_array_equal(a[name], b[name], err_msg=f"{v.name}: {name}")
        meta = json.loads((folder / "take.json").read_text())
        ref = json.loads((alone.folder / "take.json").read_text())
        for m in (meta, ref):
            m["summary"].pop("seconds")
            m.pop("video_relative")
            m.pop("checksum", None)  # of the file's text, which holds the two above
        assert meta == ref
