"""core.poses: augmentation (Sec. 4.3), the built-in library, JSON files, key matching."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fpc.core.rig.poses import (
    POSES_FORMAT,
    PoseLibrary,
    PoseLibraryError,
    augment,
    builtin_library,
    library_from_dict,
    load_library,
    match_key_names,
    solved_keys,
)
from fpc.core.rig.spec import RigError, RigSpec

KEYS = ["brow_L", "brow_R", "eyeBlink_L", "eyeBlink_R", "jawOpen", "mouthSmile_L", "mouthSmile_R"]
UPPER = np.array([True, True, True, True, False, False, False])


@pytest.fixture
def rig() -> RigSpec:
    spec = RigSpec.from_names(KEYS)
    np.testing.assert_array_equal(spec.half_mask("upper"), UPPER)
    return spec


def _distinct_library(n: int = 6) -> np.ndarray:
    """Pose i has weight (i + 1) / 10 on the left keys and jawOpen, 0 on the right keys."""
    lib = np.zeros((n, len(KEYS)), dtype=np.float32)
    for i in range(n):
        lib[i, [0, 2, 4, 5]] = (i + 1) / 10
    return lib


def test_augment_combines_upper_of_one_pose_with_lower_of_another(rig):
    lib = _distinct_library()
    samples, recipes = augment(lib, rig, count=300, seed=3, noise=0.0)
    assert samples.shape == (300, len(KEYS)) and samples.dtype == np.float32
    assert len(recipes) == 300
    mixed = 0
    for sample, r in zip(samples, recipes, strict=True):
        up = lib[r["upper"]][rig.mirror] if r["mirror_upper"] else lib[r["upper"]]
        low = lib[r["lower"]][rig.mirror] if r["mirror_lower"] else lib[r["lower"]]
        np.testing.assert_array_equal(sample[UPPER], up[UPPER])
        np.testing.assert_array_equal(sample[~UPPER], low[~UPPER])
        # Mirroring moves the weight to the right-side key.
        assert (sample[1] > 0) == r["mirror_upper"] and (sample[0] > 0) != r["mirror_upper"]
        assert (sample[6] > 0) == r["mirror_lower"]
        mixed += r["upper"] != r["lower"]
    assert mixed > 200  # two independent picks out of 6 differ 5/6 of the time


@pytest.mark.parametrize("p", [0.0, 0.2, 0.5, 1.0])
def test_mirror_rate_matches_probability(rig, p):
    _, recipes = augment(_distinct_library(), rig, count=4000, seed=1, mirror_probability=p)
    for half in ("mirror_upper", "mirror_lower"):
        rate = np.mean([r[half] for r in recipes])
        assert abs(rate - p) < 0.03, (half, rate)


def test_picks_are_uniform_over_the_library(rig):
    _, recipes = augment(_distinct_library(5), rig, count=5000, seed=2)
    counts = np.bincount([r["upper"] for r in recipes] + [r["lower"] for r in recipes], minlength=5)
    assert counts.min() > 0.8 * 2000 and counts.max() < 1.2 * 2000


def test_noise_is_uniform_within_bounds_and_zeros_stay_zero(rig):
    lib = np.where(np.arange(len(KEYS)) % 2 == 0, 0.5, 0.0).astype(np.float32)[None, :]
    samples, _ = augment(lib, rig, count=3000, seed=4, noise=0.1, mirror_probability=0.0)
    nonzero = samples[:, ::2]
    assert np.all(np.abs(nonzero - 0.5) <= 0.1 + 1e-6)
    assert abs(nonzero.mean() - 0.5) < 0.005
    # U(-a, a) has standard deviation a / sqrt(3).
    assert abs(nonzero.std() - 0.1 / np.sqrt(3)) < 0.003
    assert np.all(samples[:, 1::2] == 0.0)


def test_clamped_to_unit_interval(rig):
    lib = np.array([[0.95, 0.05, 1.0, 0.02, 0.9, 0.1, 0.97]], dtype=np.float32)
    samples, _ = augment(lib, rig, count=2000, seed=5, noise=0.15)
    assert samples.min() >= 0.0 and samples.max() <= 1.0
    assert np.any(samples == 1.0) and np.any(samples == 0.0)


def test_noise_parameter_is_respected(rig):
    lib = np.full((1, len(KEYS)), 0.5, dtype=np.float32)
    small, _ = augment(lib, rig, count=500, seed=0, noise=0.01)
    assert np.all(np.abs(small - 0.5) <= 0.01 + 1e-6)
    exact, _ = augment(lib, rig, count=10, seed=0, noise=0.0)
    assert np.all(exact == 0.5)


def test_reproducible_with_seed(rig):
    lib = _distinct_library()
    a, ra = augment(lib, rig, count=50, seed=7)
    b, rb = augment(lib, rig, count=50, seed=7)
    c, _ = augment(lib, rig, count=50, seed=8)
    np.testing.assert_array_equal(a, b)
    assert ra == rb
    assert not np.array_equal(a, c)


def test_augment_rejects_bad_input(rig):
    with pytest.raises(PoseLibraryError, match=r"expected \(n, 7\)"):
        augment(np.zeros((3, 5)), rig, count=2)
    with pytest.raises(PoseLibraryError, match="empty"):
        augment(np.zeros((0, 7)), rig, count=2)
    with pytest.raises(ValueError, match="mirror_probability"):
        augment(np.zeros((1, 7)), rig, count=2, mirror_probability=1.5)
    with pytest.raises(ValueError, match="noise"):
        augment(np.zeros((1, 7)), rig, count=2, noise=-0.1)


# ---------------------------------------------------------------- built-in library


def test_builtin_library_content():
    lib = builtin_library()
    assert len(lib) >= 100
    assert len(set(lib.names)) == len(lib.names)
    assert lib.weights.dtype == np.float32
    assert lib.weights.min() >= 0.0 and lib.weights.max() <= 1.0
    assert len(np.unique(lib.weights, axis=0)) == len(lib)  # no two poses alike
    neutral = [n for n, w in zip(lib.names, lib.weights, strict=True) if not w.any()]
    assert neutral == ["neutral"]
    names = set(lib.names)
    for viseme in ("AA", "EE", "OO", "FV", "MBP", "OH", "CH", "SS"):
        assert f"viseme_{viseme}" in names
    for emotion in ("joy", "sadness", "anger", "fear", "surprise", "disgust", "contempt"):
        assert {f"{emotion}_30", f"{emotion}_60", f"{emotion}_100"} <= names
    assert {"look_left", "look_right", "look_up", "look_down"} <= names
    assert sum(n.startswith("au") for n in names) >= 20


def test_builtin_intensities_scale_one_expression():
    lib = builtin_library()
    w = dict(zip(lib.names, lib.weights, strict=True))
    np.testing.assert_allclose(w["joy_30"], 0.3 * w["joy_100"], atol=1e-4)
    np.testing.assert_allclose(w["anger_60"], 0.6 * w["anger_100"], atol=1e-4)


def test_builtin_asymmetric_poses_are_mirror_twins():
    lib = builtin_library()
    rig = RigSpec.from_names(lib.key_names)
    w = dict(zip(lib.names, lib.weights, strict=True))
    pairs = [n[:-2] for n in lib.names if n.endswith("_L") and n[:-2] + "_R" in w]
    assert len(pairs) >= 10
    for base in pairs:
        np.testing.assert_array_equal(rig.mirror_weights(w[base + "_L"]), w[base + "_R"])
        assert not np.array_equal(w[base + "_L"], w[base + "_R"])
    # Eyes look together: looking left is the left eye out and the right eye in.
    k = lib.key_names.index
    look = w["look_left"]
    assert look[k("eyeLookOut_L")] == 1.0 and look[k("eyeLookIn_R")] == 1.0
    assert look[k("eyeLookIn_L")] == 0.0


def test_builtin_keys_are_the_ict_rig_names(shared_data):
    data = np.load(shared_data / "ict_facekit" / "ict_face_rig.npz", allow_pickle=False)
    ict = [str(n) for n in data["expression_names"]]
    lib = builtin_library()
    assert set(lib.key_names) <= set(ict)
    mapped, unknown = lib.for_rig(ict)
    assert unknown == []
    np.testing.assert_array_equal(
        mapped.weights, lib.weights[:, [lib.key_names.index(n) for n in ict]]
    )


# ---------------------------------------------------------------- JSON files


def _write(tmp_path, data) -> str:
    path = tmp_path / "lib.json"
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return str(path)


def test_json_round_trip_with_frames(tmp_path):
    lib = PoseLibrary(["a", "b"], ["x", "y"], [[0.25, 0.0], [1.0, 0.5]], "t", [3.0, 10.0])
    lib.save(tmp_path / "lib.json")
    back = load_library(tmp_path / "lib.json")
    assert back.names == ["a", "b"] and back.key_names == ["x", "y"]
    np.testing.assert_array_equal(back.weights, lib.weights)
    assert back.frames == [3.0, 10.0]
    assert not list(tmp_path.glob(".*.tmp"))


def test_json_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.json"
    with pytest.raises(PoseLibraryError, match=r"nope\.json: pose library file not found"):
        load_library(missing)
    path = _write(tmp_path, {"format": "something-else", "version": 1, "poses": []})
    with pytest.raises(PoseLibraryError, match=r"lib\.json: not an FPC pose library"):
        load_library(path)
    path = _write(tmp_path, {"format": POSES_FORMAT, "version": 7, "poses": []})
    with pytest.raises(
        PoseLibraryError, match=r"lib\.json: pose library version 7 is not supported"
    ):
        load_library(path)
    path = _write(tmp_path, "{broken")
    with pytest.raises(PoseLibraryError, match=r"lib\.json: not valid JSON"):
        load_library(path)
    path = _write(tmp_path, {"format": POSES_FORMAT, "version": 1, "poses": []})
    with pytest.raises(PoseLibraryError, match="has no poses"):
        load_library(path)


def test_json_rejects_bad_weights():
    base = {"format": POSES_FORMAT, "version": 1}
    with pytest.raises(
        PoseLibraryError, match=r"src: pose 'big' sets jawOpen to 1.5; weights must be in \[0, 1\]"
    ):
        library_from_dict({**base, "poses": [{"name": "big", "weights": {"jawOpen": 1.5}}]}, "src")
    with pytest.raises(PoseLibraryError, match="must be in"):
        library_from_dict({**base, "poses": [{"name": "neg", "weights": {"jawOpen": -0.1}}]}, "src")
    with pytest.raises(PoseLibraryError, match="weights must be numbers"):
        library_from_dict({**base, "poses": [{"name": "s", "weights": {"jawOpen": "lots"}}]}, "src")
    with pytest.raises(PoseLibraryError, match="pose 0 must be an object"):
        library_from_dict({**base, "poses": ["jawOpen"]}, "src")


# ---------------------------------------------------------------- key matching

ARKIT_SUBSET = ["eyeBlinkLeft", "eyeBlinkRight", "browInnerUp", "cheekPuff", "jawOpen",
                "mouthLeft", "mouthRight", "mouthSmileLeft", "mouthSmileRight", "tongueOut"]  # fmt: skip


def test_match_key_names_across_styles():
    lib_keys = ["eyeBlink_L", "eyeBlink_R", "browInnerUp_L", "browInnerUp_R", "cheekPuff_L",
                "jawOpen", "mouthLeft", "mouthSmile_R", "noseSneer_L"]  # fmt: skip
    mapping = match_key_names(lib_keys, ARKIT_SUBSET)
    assert mapping == {
        "eyeBlink_L": ["eyeBlinkLeft"],
        "eyeBlink_R": ["eyeBlinkRight"],
        "browInnerUp_L": ["browInnerUp"],
        "browInnerUp_R": ["browInnerUp"],
        "cheekPuff_L": ["cheekPuff"],
        "jawOpen": ["jawOpen"],
        "mouthLeft": ["mouthLeft"],
        "mouthSmile_R": ["mouthSmileRight"],
    }
    # Other styles, and a centre key driving both sides.
    assert match_key_names(["eyeBlink_L", "JawOpen", "cheekPuff"],
                           ["eye_blink.L", "jaw_open", "cheekPuff_L", "cheekPuff_R"]) == {
        "eyeBlink_L": ["eye_blink.L"],
        "JawOpen": ["jaw_open"],
        "cheekPuff": ["cheekPuff_L", "cheekPuff_R"],
    }  # fmt: skip


def test_builtin_for_arkit_left_right_rig():
    lib = builtin_library()
    mapped, unknown = lib.for_rig(ARKIT_SUBSET)
    assert unknown == [
        k for k in lib.key_names if k not in match_key_names(lib.key_names, ARKIT_SUBSET)
    ]
    assert "eyeBlink_L" not in unknown and "browInnerUp_L" not in unknown
    assert "noseSneer_L" in unknown  # the subset has no noseSneer
    w = dict(zip(mapped.names, mapped.weights, strict=True))
    col = ARKIT_SUBSET.index
    assert w["wink_L"][col("eyeBlinkLeft")] == 1.0 and w["wink_L"][col("eyeBlinkRight")] == 0.0
    assert w["wink_R"][col("eyeBlinkRight")] == 1.0
    assert w["au01_inner_brow_raiser"][col("browInnerUp")] == 1.0
    assert w["cheek_puff_one_side_L"][col("cheekPuff")] == pytest.approx(0.9)
    assert np.all(mapped.weights[:, col("tongueOut")] == 0.0)
    assert mapped.key_names == ARKIT_SUBSET


def test_for_rig_reports_unknown_keys():
    lib = PoseLibrary(["p"], ["jawOpen", "tongueOut", "foo"], [[0.5, 0.7, 0.2]], "mine")
    mapped, unknown = lib.for_rig(["jawOpen", "eyeBlink_L"])
    assert unknown == ["tongueOut", "foo"]
    np.testing.assert_array_equal(mapped.weights, [[0.5, 0.0]])


def test_builtin_json_is_in_sync_with_its_generator():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[3] / "tools" / "make_builtin_poses.py"
    spec = importlib.util.spec_from_file_location("make_builtin_poses", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    recipes = module.build()
    lib = builtin_library()
    assert lib.names == list(recipes)
    for name, weights in zip(lib.names, lib.weights, strict=True):
        expected = np.zeros(len(lib.key_names), dtype=np.float32)
        for key, w in recipes[name].items():
            expected[lib.key_names.index(key)] = w
        np.testing.assert_allclose(weights, expected, atol=1e-4, err_msg=name)


def test_builtin_poses_avoid_contradictory_keys():
    """No pose drives two opposing actions of one feature at once (e.g. blink + wide)."""
    lib = builtin_library()
    k = {n: i for i, n in enumerate(lib.key_names)}
    opposed = [("jawLeft", "jawRight"), ("mouthLeft", "mouthRight")]
    for s in "LR":
        opposed += [(f"eyeBlink_{s}", f"eyeWide_{s}"), (f"mouthSmile_{s}", f"mouthFrown_{s}"),
                    (f"eyeLookIn_{s}", f"eyeLookOut_{s}"), (f"eyeLookUp_{s}", f"eyeLookDown_{s}"),
                    (f"browDown_{s}", f"browOuterUp_{s}")]  # fmt: skip
    for name, w in zip(lib.names, lib.weights, strict=True):
        for a, b in opposed:
            assert min(w[k[a]], w[k[b]]) <= 0.25, (name, a, b)


def test_builtin_keys_are_the_sample_rig_keys():
    sample = pytest.importorskip("fpc.core.sample_head.keys")
    assert sorted(builtin_library().key_names) == sorted(sample.KEY_NAMES)


def test_solved_keys_are_those_the_library_moves():
    spec = RigSpec.from_names(
        ["eyeBlink_L", "eyeBlink_R", "jawOpen", "headWide", "smile_L", "smile_R"]
    )
    lib = PoseLibrary(
        ["rest", "blink", "open", "smirk"],
        list(spec.key_names),
        [[0, 0, 0, 0, 0, 0], [1, 1, 0, 0, 0, 0], [0, 0, 0.6, 0, 0, 0], [0, 0, 0, 0, 0.5, 0]],
        "mine",
    )
    assert lib.moved_keys() == ["eyeBlink_L", "eyeBlink_R", "jawOpen", "smile_L"]
    sub, narrowed, left = solved_keys(spec, lib)
    assert sub.key_names == narrowed.key_names == ["eyeBlink_L", "eyeBlink_R", "jawOpen", "smile_L"]
    assert left == ["headWide", "smile_R"]
    assert sub.halves == ["upper", "upper", "lower", "lower"]
    assert sub.mirror == [1, 0, 2, 3]  # smile_L's twin is left out: a centre key now
    np.testing.assert_array_equal(narrowed.weights[3], [0, 0, 0, 0.5])
    assert narrowed.names == lib.names
    again = solved_keys(spec, narrowed)  # a narrowed library narrows to itself
    assert again[0].key_names == sub.key_names and again[2] == left
    with pytest.raises(PoseLibraryError, match="no pose moves any of the rig's keys"):
        solved_keys(spec, PoseLibrary(["rest"], list(spec.key_names), [[0] * 6], "flat"))
    with pytest.raises(PoseLibraryError, match="keys the rig lacks: tongueOut"):
        solved_keys(spec, PoseLibrary(["t"], ["tongueOut"], [[1.0]], "other"))
    with pytest.raises(RigError, match="no shape keys named nope"):
        spec.subset(["jawOpen", "nope"])
