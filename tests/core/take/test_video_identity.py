"""What a take's video is: frame patterns, fingerprints of moved copies, short reads."""

from __future__ import annotations

import shutil

from synthetic_media import write_take_video

from fpc.core.take import take_folder, video


def test_frame_patterns_need_exactly_one_printf_number():
    assert video.frame_pattern("frame_%04d.png").match("frame_0012.png").group(1) == "0012"
    assert video.frame_pattern("shot_%d.jpg").match("shot_7.jpg")
    assert video.frame_pattern("100%%_%03d.png").match("100%_001.png")
    assert video.frame_pattern("50%_speed.mpg") is None
    assert video.frame_pattern("a_%d_%d.png") is None
    assert video.frame_pattern("plain.png") is None


def test_an_existing_file_with_a_percent_is_a_video(tmp_path):
    clip = tmp_path / "clip_%03d.avi"  # looks like a pattern, is a file
    write_take_video(clip, frames=4, blank=())
    source = video.open_video(clip)
    assert source.info.kind == "video" and source.count_frames() == 4


def test_fingerprints_follow_the_content_not_the_path(tmp_path):
    write_take_video(tmp_path / "a.avi", frames=4, blank=())
    write_take_video(tmp_path / "b.avi", frames=5, blank=())
    shutil.copy(tmp_path / "a.avi", tmp_path / "moved.avi")
    fa = video.fingerprint(tmp_path / "a.avi")
    assert fa == video.fingerprint(tmp_path / "moved.avi")
    assert fa != video.fingerprint(tmp_path / "b.avi")
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "f_1.png").write_bytes(b"1")
    before = video.fingerprint(frames)
    (frames / "f_2.png").write_bytes(b"22")
    assert video.fingerprint(frames) != before


def test_same_video_by_path_fingerprint_or_a_moved_old_take(tmp_path):
    write_take_video(tmp_path / "a.avi", frames=4, blank=())
    write_take_video(tmp_path / "b.avi", frames=5, blank=())
    a, b = tmp_path / "a.avi", tmp_path / "b.avi"
    meta = {"video": str(a.resolve()), "video_fingerprint": video.fingerprint(a)}
    assert take_folder.same_video(meta, a, video.fingerprint(a))
    assert not take_folder.same_video(meta, b, video.fingerprint(b))
    shutil.copy(a, tmp_path / "copy.avi")
    assert take_folder.same_video(meta, tmp_path / "copy.avi", video.fingerprint(a))
    old = {"video": str(tmp_path / "gone.avi")}  # an older take, its video moved away
    assert take_folder.same_video(old, b, video.fingerprint(b))
    assert not take_folder.same_video({"video": str(a)}, b, video.fingerprint(b))


def test_short_read_note_only_for_videos_that_lose_frames():
    info = video.VideoInfo("v.mp4", "video", 25.0, 16, 64, 64)
    assert video.short_read_note(info, 16) is None
    note = video.short_read_note(info, 9)
    assert note.startswith("v.mp4: the container claims 16 frames but only 9 could be read")
    assert "after frame 8" in note
    images = video.VideoInfo("seq", "images", 25.0, 16, 64, 64)
    assert video.short_read_note(images, 9) is None


def _program_stream(packets: int, end_code: bool) -> bytes:
    """A minimal MPEG-1 program stream: pack headers and video PES packets of 100 bytes."""
    pack = b"\x00\x00\x01\xba" + bytes([0x21, 0, 1, 0, 1, 0x80, 0, 1])  # MPEG-1: 12 bytes
    pes = b"\x00\x00\x01\xe0" + (100).to_bytes(2, "big") + bytes(range(100))
    return (pack + pes) * packets + (b"\x00\x00\x01\xb9" if end_code else b"")


def test_a_program_stream_cut_inside_a_packet_is_noticed(tmp_path):
    path = tmp_path / "v.mpg"
    for end_code in (False, True):
        whole = _program_stream(5, end_code)
        path.write_bytes(whole)
        assert video.mpeg_ps_cut_short(path) is False
        for cut in (len(whole) - 1 - 4 * end_code, 12 + 50, 3 * 118 + 5, 3 * 118 + 3):
            path.write_bytes(whole[:cut])
            assert video.mpeg_ps_cut_short(path) is True, cut
    path.write_bytes(_program_stream(5, False)[: 3 * 118])  # cut exactly between packs
    assert video.mpeg_ps_cut_short(path) is False  # a short stream, indistinguishable
    path.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(100))
    assert video.mpeg_ps_cut_short(path) is None  # not a program stream
    assert video.mpeg_ps_cut_short(tmp_path / "missing.mpg") is None
    path.write_bytes(_program_stream(5, False)[:400])
    info = video.VideoInfo(str(path), "video", 25.0, 3, 64, 64)
    note = video.short_read_note(info, 3)
    assert note.startswith(f"{path}: the file ends inside an MPEG packet (it was cut short")
    assert "the take has the 3 frames read" in note


def test_a_cut_recording_is_noted_in_its_take(shared_data, tmp_path):
    from synthetic_media import preprocess_haar

    whole = (shared_data / "videos" / "grid_bbaf2n.mpg").read_bytes()
    cut = tmp_path / "cut.mpg"
    cut.write_bytes(whole[: len(whole) // 10 + 7])  # as an interrupted copy leaves it
    take = preprocess_haar(cut, tmp_path / "cut.fpctake")
    assert take.frame_count < 12
    meta = (tmp_path / "cut.fpctake" / "take.json").read_text()
    assert "ends inside an MPEG packet" in meta


def test_unfinished_and_foreign_takes(tmp_path):
    folder = tmp_path / "t.fpctake"
    folder.mkdir()
    assert not take_folder.is_unfinished_take(folder)
    (folder / "detect.partial.npz").write_bytes(b"x")
    assert take_folder.is_unfinished_take(folder)
    write_take_video(tmp_path / "a.avi", frames=4, blank=())
    assert not take_folder.take_of_another_video(folder, tmp_path / "a.avi")  # no take.json
