"""What a live run says about itself: its figures, and why it drops frames."""

from __future__ import annotations

import json

from fpc.core.pipeline.live_run import (
    BUSY_DROP_SHARE,
    RIG_PREFIX,
    STATS_PREFIX,
    LiveStats,
    busy_hint,
)


def test_busy_hint_names_the_share_of_dropped_frames_above_five_percent():
    assert BUSY_DROP_SHARE == 0.05
    assert busy_hint(1800, 0) == ""
    assert busy_hint(1800, 90) == ""  # 5 % exactly: not above
    assert "5 % of frames dropped" in busy_hint(1800, 91)
    hint = busy_hint(1800, 210)
    assert hint.startswith(": 12 % of frames dropped, the CPU is too busy")
    assert "close other programs" in hint
    assert busy_hint(20, 20) == ""  # too few frames to tell


def test_live_stats_line_carries_the_hint_only_when_frames_are_lost():
    busy = LiveStats(read=1800, solved=1590, dropped=210, faces=1590, seconds=60.0)
    assert busy.line().endswith(busy_hint(1800, 210))
    assert "26.5 fps" in busy.line()
    calm = LiveStats(read=1800, solved=1800, dropped=0, faces=1800, seconds=60.0)
    assert "busy" not in calm.line()
    assert calm.line().endswith("face in 1800 of 1800")


def test_the_panel_status_says_the_cpu_is_busy():
    from fpc.fpc_addon.jobs.live_session import LiveSession

    session = LiveSession(["live"], lambda frame, keys: None)
    session._launched.set()
    session._line(RIG_PREFIX + json.dumps({"keys": ["jawOpen"], "fps": 30.0}))
    session._line(STATS_PREFIX + json.dumps({"fps": 26.5, "dropped": 210, "read": 1800}))
    assert "210 dropped: 12 % of frames dropped, the CPU is too busy" in session.status_text()
    session._line(STATS_PREFIX + json.dumps({"fps": 30.0, "dropped": 0, "read": 1800}))
    assert session.status_text().endswith("0 dropped")
