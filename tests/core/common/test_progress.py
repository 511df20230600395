"""ETA arithmetic shared by the console, the job runner and the render operator."""

from fpc.core.common.progress import eta_seconds, format_seconds


def test_eta_uses_only_this_runs_rate():
    # 10 s for 5 units of this run (20 were on disk already): 2 s/unit, 75 units left.
    assert eta_seconds(10.0, done=25, total=100, start=20) == 150.0
    assert eta_seconds(10.0, done=20, total=100, start=20) is None  # nothing done yet
    assert format_seconds(150.0) == "2:30"
