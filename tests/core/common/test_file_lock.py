"""core.common.file_lock: one holder at a time, the others wait and are told, cancel while
waiting, and a holder that dies releases the lock."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from fpc.core.common.file_lock import exclusive
from fpc.core.common.progress import Cancelled


def test_a_second_holder_waits_is_told_and_runs_after_the_first(tmp_path):
    target = tmp_path / "encoder.pt"
    events: list[str] = []
    held, release = threading.Event(), threading.Event()

    def first():
        with exclusive(target):
            events.append("first in")
            held.set()
            release.wait(10)
            events.append("first out")

    thread = threading.Thread(target=first)
    thread.start()
    held.wait(10)
    told = []

    def second():
        with exclusive(target, waiting=lambda: told.append(1), poll_s=0.01):
            events.append("second in")

    other = threading.Thread(target=second)
    other.start()
    time.sleep(0.2)
    assert events == ["first in"] and told == [1]  # waiting, told once
    release.set()
    thread.join(10)
    other.join(10)
    assert events == ["first in", "first out", "second in"] and told == [1]
    assert (tmp_path / "encoder.pt.lock").is_file()


def test_cancel_while_waiting_and_release_after_an_error(tmp_path):
    target = tmp_path / "x"
    with exclusive(target):
        with pytest.raises(Cancelled, match="while waiting for .*x.lock"):
            with exclusive(target, should_cancel=lambda: True, poll_s=0.01):
                pass
    with pytest.raises(RuntimeError):
        with exclusive(target):
            raise RuntimeError("the work failed")
    with exclusive(target, should_cancel=lambda: True):  # free again: no wait, no cancel
        pass


def test_a_holder_that_dies_releases_the_lock(tmp_path):
    target = tmp_path / "y"
    code = (
        "import sys, time\n"
        "from fpc.core.common.file_lock import exclusive\n"
        f"with exclusive({str(target)!r}):\n"
        "    print('held', flush=True)\n"
        "    time.sleep(60)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(Cancelled):
            with exclusive(target, should_cancel=lambda: True, poll_s=0.01):
                pass
        holder.kill()
        holder.wait(10)
        with exclusive(target, should_cancel=lambda: True):  # the OS released it
            pass
    finally:
        holder.kill()
