"""core.rig: halves and mirror pairs from name rules, overrides, serialisation."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.rig.spec import (
    RigError,
    RigSpec,
    check_same_keys,
    half_from_name,
    mirrored_name,
    overrides_from_json,
    overrides_to_json,
    split_side,
)

# ARKit's 52 names in the Apple (Left/Right) style.
ARKIT = [
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight",
    "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight", "eyeWideRight", "jawForward",
    "jawLeft", "jawRight", "jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft",
    "mouthRight", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft",
    "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft",
    "mouthUpperUpRight", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft",
    "browOuterUpRight", "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "noseSneerLeft",
    "noseSneerRight", "tongueOut",
]  # fmt: skip
ARKIT_UPPER = {n for n in ARKIT if n.startswith(("eye", "brow", "cheekSquint", "noseSneer"))}


def _underscore_style(name: str) -> str:
    for side, token in (("Left", "_L"), ("Right", "_R")):
        if name.endswith(side) and name not in ("jawLeft", "jawRight", "mouthLeft", "mouthRight"):
            return name[: -len(side)] + token
    return name


ARKIT_UNDERSCORE = [_underscore_style(n) for n in ARKIT]


@pytest.mark.parametrize("names", [ARKIT, ARKIT_UNDERSCORE], ids=["LeftRight", "_L_R"])
def test_arkit_halves_in_both_styles(names):
    spec = RigSpec.from_names(names)
    assert spec.unassigned == []
    upper = {n for n, h in zip(names, spec.halves, strict=True) if h == "upper"}
    expected = (
        {_underscore_style(n) for n in ARKIT_UPPER} if names is ARKIT_UNDERSCORE else ARKIT_UPPER
    )
    assert upper == expected
    assert len(upper) == 23
    for name in ("jawOpen", "cheekPuff", "mouthClose", "tongueOut", "mouthLeft"):
        assert spec.halves[names.index(name)] == "lower"


@pytest.mark.parametrize("names", [ARKIT, ARKIT_UNDERSCORE], ids=["LeftRight", "_L_R"])
def test_arkit_mirror_pairs_in_both_styles(names):
    spec = RigSpec.from_names(names)
    pairs = spec.mirror_pairs()
    # 18 sided bases + jawLeft/Right + mouthLeft/Right.
    assert len(pairs) == 20
    i = names.index
    left = "eyeBlinkLeft" if names is ARKIT else "eyeBlink_L"
    right = "eyeBlinkRight" if names is ARKIT else "eyeBlink_R"
    assert spec.mirror[i(left)] == i(right) and spec.mirror[i(right)] == i(left)
    assert spec.mirror[i("jawLeft")] == i("jawRight")
    assert spec.mirror[i("mouthLeft")] == i("mouthRight")
    for centre in ("jawOpen", "browInnerUp", "cheekPuff", "mouthPucker", "tongueOut"):
        assert spec.mirror[i(centre)] == i(centre)
    # Mirroring is an involution.
    assert [spec.mirror[j] for j in spec.mirror] == list(range(len(names)))


@pytest.mark.parametrize(
    ("name", "twin", "base", "side"),
    [
        ("eyeBlink_L", "eyeBlink_R", "eyeblink", "L"),
        ("eyeBlinkLeft", "eyeBlinkRight", "eyeblink", "L"),
        ("brow.R", "brow.L", "brow", "R"),
        ("lip-l", "lip-r", "lip", "L"),
        ("L_cheek", "R_cheek", "cheek", "L"),
        ("r.eyelid", "l.eyelid", "eyelid", "R"),
        ("eye_blink_left", "eye_blink_right", "eyeblink", "L"),
        ("LEFT_EYE_closed", "RIGHT_EYE_closed", "eyeclosed", "L"),
        ("smileLeftStrong", "smileRightStrong", "smilestrong", "L"),
        ("jawOpen", None, "jawopen", None),
        ("bright", None, "bright", None),  # "right" inside a word is not a side
        ("eyeBright", None, "eyebright", None),
        ("Lip", None, "lip", None),
    ],
)
def test_side_tokens(name, twin, base, side):
    assert mirrored_name(name) == twin
    assert split_side(name) == (base, side)


def test_other_styles_pair_and_split():
    names = ["Basis_jaw", "brow_up.L", "brow_up.R", "L_eye_close", "R_eye_close", "mouth_smile_l",
             "mouth_smile_r", "TongueOut"]  # fmt: skip
    spec = RigSpec.from_names(names)
    assert spec.mirror_pairs() == [
        ("brow_up.L", "brow_up.R"),
        ("L_eye_close", "R_eye_close"),
        ("mouth_smile_l", "mouth_smile_r"),
    ]
    assert spec.halves == ["lower", "upper", "upper", "upper", "upper", "lower", "lower", "lower"]


def test_unassigned_keys_default_to_lower_and_are_listed():
    spec = RigSpec.from_names(["eyeBlink_L", "phoneme_x", "Key 7"])
    assert spec.unassigned == ["phoneme_x", "Key 7"]
    assert spec.halves == ["upper", "lower", "lower"]
    assert half_from_name("phoneme_x") is None


def test_half_overrides_win_and_are_validated():
    spec = RigSpec.from_names(
        ["eyeBlink_L", "phoneme_x"], half_overrides={"phoneme_x": "upper", "eyeBlink_L": "lower"}
    )
    assert spec.halves == ["lower", "upper"]
    assert spec.unassigned == []
    with pytest.raises(RigError, match="must be 'upper' or 'lower'"):
        RigSpec.from_names(["a"], half_overrides={"a": "middle"})
    with pytest.raises(RigError, match="half override names unknown shape keys: nope"):
        RigSpec.from_names(["a"], half_overrides={"nope": "upper"})


def test_mirror_overrides_repair_pairs():
    names = ["smile_L", "smile_R", "sideA", "sideB", "centre"]
    spec = RigSpec.from_names(names, mirror_overrides={"sideA": "sideB"})
    assert spec.mirror == [1, 0, 3, 2, 4]
    # Re-pairing smile_L with centre frees smile_R.
    spec = RigSpec.from_names(names, mirror_overrides={"smile_L": "centre"})
    assert spec.mirror == [4, 1, 2, 3, 0]
    # "" marks a centre key.
    spec = RigSpec.from_names(names, mirror_overrides={"smile_R": ""})
    assert spec.mirror == [0, 1, 2, 3, 4]
    with pytest.raises(RigError, match="no shape key named 'ghost'"):
        RigSpec.from_names(names, mirror_overrides={"smile_L": "ghost"})


def test_mirror_weights_swaps_twins():
    spec = RigSpec.from_names(["a_L", "a_R", "c"])
    poses = np.array([[0.2, 0.7, 0.5], [1.0, 0.0, 0.1]], dtype=np.float32)
    np.testing.assert_array_equal(spec.mirror_weights(poses), poses[:, [1, 0, 2]])
    assert spec.mirror_weights(poses)[0, 0] == np.float32(0.7)


def test_half_mask():
    spec = RigSpec.from_names(["browDown_L", "jawOpen", "eyeWide_R"])
    np.testing.assert_array_equal(spec.half_mask("upper"), [True, False, True])
    np.testing.assert_array_equal(spec.half_mask("lower"), [False, True, False])
    with pytest.raises(ValueError, match="half must be"):
        spec.half_mask("left")


def test_errors_for_empty_and_duplicate_names():
    with pytest.raises(RigError, match="no shape keys"):
        RigSpec.from_names([])
    with pytest.raises(RigError, match="duplicate shape-key names: a"):
        RigSpec.from_names(["a", "b", "a"])


def test_dict_round_trip_keeps_overrides():
    spec = RigSpec.from_names(
        ["smile_L", "smile_R", "x", "y"], half_overrides={"x": "upper"}, mirror_overrides={"x": "y"}
    )
    back = RigSpec.from_dict(spec.to_dict())
    assert back.key_names == spec.key_names
    assert back.halves == spec.halves == ["lower", "lower", "upper", "lower"]
    assert back.mirror == spec.mirror == [1, 0, 3, 2]
    with pytest.raises(RigError, match="mirror pair 'x'/'ghost'"):
        RigSpec.from_dict({**spec.to_dict(), "mirror_pairs": [["x", "ghost"]]})


def test_overrides_json_round_trip_and_errors():
    halves, mirror = {"a": "upper"}, {"b": "c", "d": ""}
    assert overrides_from_json(overrides_to_json(halves, mirror)) == (halves, mirror)
    assert overrides_from_json("") == ({}, {})
    with pytest.raises(RigError, match="not valid JSON"):
        overrides_from_json("{oops")
    with pytest.raises(RigError, match="must be a JSON object"):
        overrides_from_json("[1, 2]")


def test_check_same_keys_names_the_differences():
    check_same_keys(["a", "b"], ["a", "b"], "Head2")
    with pytest.raises(RigError, match=r"Head2: .*missing b; extra z"):
        check_same_keys(["a", "b"], ["a", "z"], "Head2")
    with pytest.raises(RigError, match="different order"):
        check_same_keys(["a", "b"], ["b", "a"], "Head3")


def test_ict_rig_names(shared_data):
    data = np.load(shared_data / "ict_facekit" / "ict_face_rig.npz", allow_pickle=False)
    names = [str(n) for n in data["expression_names"]]
    spec = RigSpec.from_names(names)
    assert spec.unassigned == []
    assert len(spec.mirror_pairs()) == 22  # 20 sided bases + jaw and mouth Left/Right
    assert sum(h == "upper" for h in spec.halves) == 24
