"""core.take.face_choice: the actor chosen by rule, followed across frames (actors who
cross do not swap), chosen again after it is lost, and the crowd note; then a real
two-actor clip (two recordings side by side) preprocessed with each choice."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.take.face_choice import (
    REACQUIRE_FRAMES,
    FaceChoiceError,
    FaceChooser,
    crowd_note,
    parse_face,
)


def _box(cx: float, cy: float = 100.0, side: float = 60.0) -> np.ndarray:
    return np.array([cx - side / 2, cy - side / 2, cx + side / 2, cy + side / 2])


def test_the_rule_picks_largest_left_right_or_the_nth_from_the_left():
    boxes = [_box(300, side=50), _box(100, side=40), _box(200, side=70)]
    assert FaceChooser("largest").by_rule(boxes) == 2
    assert FaceChooser("left").by_rule(boxes) == 1
    assert FaceChooser("right").by_rule(boxes) == 0
    assert FaceChooser(2).by_rule(boxes) == 2 and FaceChooser("3").by_rule(boxes) == 0
    assert FaceChooser(4).by_rule(boxes) is None  # no 4th face
    assert parse_face(" Left ") == "left" and parse_face("2") == 2
    for bad in ("0", "middle", "-1"):
        with pytest.raises(FaceChoiceError, match="use largest, left, right or the face's number"):
            parse_face(bad)


def test_two_actors_who_cross_do_not_swap():
    """A walks right, B walks left; they pass each other (boxes overlap, listed in either
    order): the chooser stays with A the whole way."""
    chooser = FaceChooser("left")
    frames = 21
    followed = []
    for t in range(frames):
        a, b = _box(100 + 10 * t, side=60), _box(300 - 10 * t, side=56)
        boxes = [b, a] if t % 2 else [a, b]  # the detector's order means nothing
        followed.append(boxes[chooser.pick(boxes)])
    xs = [(box[0] + box[2]) / 2 for box in followed]
    np.testing.assert_allclose(xs, [100 + 10 * t for t in range(frames)])
    static = FaceChooser("left", follow=False)  # no following: the rule every frame
    assert static.pick([_box(300 - 10 * 20), _box(100 + 10 * 20)]) == 0


def test_a_lost_actor_is_chosen_again_by_the_rule_and_a_resumed_run_follows_its_face():
    chooser = FaceChooser("right")
    assert chooser.pick([_box(100), _box(400)]) == 1
    for _ in range(REACQUIRE_FRAMES):
        assert chooser.pick([]) is None
    assert chooser.pick([_box(120), _box(380)]) == 1  # still followed: nearest
    for _ in range(REACQUIRE_FRAMES + 1):
        chooser.pick([])
    assert chooser.pick([_box(400), _box(150)]) == 0  # lost for long: the rightmost again
    resumed = FaceChooser("largest")
    resumed.resume(_box(100, side=40))
    assert resumed.pick([_box(400, side=90), _box(104, side=40)]) == 1
    assert resumed.last == 2


def test_the_crowd_note_says_how_many_faces_and_which_is_followed():
    assert crowd_note([1, 1, 0, 1], "largest") == ""
    note = crowd_note([1, 2, 3, 2, 0], 2)
    assert note.startswith("up to 3 faces in a frame, more than one on 3 of 5 frames")
    assert "following face 2 from the left (--face largest|left|right|N" in note


def test_a_real_two_actor_clip_follows_the_chosen_actor(shared_data, tmp_path):
    """Two recordings side by side: both faces are seen on every frame, reported, and
    each choice follows its actor."""
    cv2 = pytest.importorskip("cv2")
    pytest.importorskip("mediapipe")
    from fpc.core.take.preprocess import preprocess_take

    left = cv2.VideoCapture(str(shared_data / "videos" / "grid_pwij3p.mpg"))
    right = cv2.VideoCapture(str(shared_data / "videos" / "grid_bbaf2n.mpg"))
    frames = tmp_path / "pair"
    frames.mkdir()
    for t in range(20):
        pair = np.concatenate([left.read()[1], right.read()[1]], 1)
        cv2.imwrite(str(frames / f"{t:05d}.png"), pair)
    width = pair.shape[1]
    for choice, inside in (("left", lambda x: x < width / 2), ("right", lambda x: x > width / 2),
                           ("2", lambda x: x > width / 2)):  # fmt: skip
        take = preprocess_take(frames, tmp_path / f"{choice}.fpctake", face=choice, fps=25)
        xs = take.raw_landmarks[:, :, 0].mean(1)  # source px
        assert take.face_found.all() and all(inside(x) for x in xs), (choice, xs)
        assert take.meta["faces_most"] == 2 and take.meta["faces_crowded"] == 20
        assert (
            "up to 2 faces in a frame, more than one on 20 of 20 frames" in take.meta["face_note"]
        )
