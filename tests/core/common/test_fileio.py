"""Shared helpers for writers that need a file name, and SIGTERM as Ctrl-C."""

from __future__ import annotations

import os
import signal
import time

import pytest

from fpc.core.common.fileio import atomic_output
from fpc.core.common.progress import sigterm_as_interrupt


def test_atomic_output_renames_into_place_and_keeps_the_suffix(tmp_path):
    path = tmp_path / "sub" / "clip.mp4"
    path.parent.mkdir()
    path.write_text("old")
    with atomic_output(path) as tmp:
        assert tmp.parent == path.parent and tmp.suffix == ".mp4"
        assert not tmp.exists()  # a fresh name (Blender backs up existing files)
        assert path.read_text() == "old"  # the old file stays until the block ends
        tmp.write_text("new")
    assert path.read_text() == "new"
    assert sorted(p.name for p in path.parent.iterdir()) == ["clip.mp4"]


def test_atomic_output_removes_the_temp_file_on_error(tmp_path):
    path = tmp_path / "new" / "rig.blend"
    with pytest.raises(RuntimeError, match="writer failed"):
        with atomic_output(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer failed")
    assert list(path.parent.iterdir()) == []  # folder made, nothing left in it


def test_sigterm_as_interrupt_raises_keyboard_interrupt_and_restores_the_handler():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        with sigterm_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(10)  # the handler interrupts this at once
    assert signal.getsignal(signal.SIGTERM) is before
