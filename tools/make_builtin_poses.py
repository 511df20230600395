"""Write ``core/data/builtin_poses.json``: FPC's built-in pose library.

Run ``python tools/make_builtin_poses.py`` from the repository root after editing the
recipes below. Keys use the ARKit names with ``_L/_R`` sides (the ICT-FaceKit and
sample-rig convention); ``PoseLibrary.for_rig`` maps them to other naming styles.
``_L`` is the subject's left side.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "core" / "data" / "builtin_poses.json"

SIDED = (
    "browDown", "browInnerUp", "browOuterUp", "cheekPuff", "cheekSquint", "eyeBlink",
    "eyeLookDown", "eyeLookIn", "eyeLookOut", "eyeLookUp", "eyeSquint", "eyeWide",
    "mouthDimple", "mouthFrown", "mouthLowerDown", "mouthPress", "mouthSmile",
    "mouthStretch", "mouthUpperUp", "noseSneer",
)  # fmt: skip
CENTRE = (
    "jawForward", "jawLeft", "jawOpen", "jawRight", "mouthClose", "mouthFunnel", "mouthLeft",
    "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower",
    "mouthShrugUpper",
)  # fmt: skip
KEY_NAMES = sorted([f"{b}_{s}" for b in SIDED for s in "LR"] + list(CENTRE))


def both(**weights: float) -> dict[str, float]:
    """Symmetric weights: sided bases get _L and _R, centre keys stay as they are."""
    out: dict[str, float] = {}
    for base, w in weights.items():
        if base in SIDED:
            out[f"{base}_L"] = out[f"{base}_R"] = w
        else:
            out[base] = w
    return out


def side(s: str, **weights: float) -> dict[str, float]:
    """Weights on one side only (``s`` is "L" or "R")."""
    return {f"{base}_{s}": w for base, w in weights.items()}


def mirror(pose: dict[str, float]) -> dict[str, float]:
    """Swap _L and _R (and the centre left/right keys)."""
    swap = {"jawLeft": "jawRight", "jawRight": "jawLeft", "mouthLeft": "mouthRight",
            "mouthRight": "mouthLeft"}  # fmt: skip
    out = {}
    for key, w in pose.items():
        if key.endswith("_L"):
            key = key[:-2] + "_R"
        elif key.endswith("_R"):
            key = key[:-2] + "_L"
        out[swap.get(key, key)] = w
    return out


def merge(*poses: dict[str, float]) -> dict[str, float]:
    """Union of poses; a key set twice keeps the larger weight."""
    out: dict[str, float] = {}
    for pose in poses:
        for key, w in pose.items():
            out[key] = max(out.get(key, 0.0), w)
    return out


def scale(pose: dict[str, float], factor: float) -> dict[str, float]:
    return {k: w * factor for k, w in pose.items()}


# Full-intensity basic emotions (after FACS/EMFACS prototypes).
EMOTIONS = {
    "joy": both(mouthSmile=0.9, cheekSquint=0.6, eyeSquint=0.35, mouthDimple=0.2, jawOpen=0.08),
    "sadness": both(
        browInnerUp=0.85,
        mouthFrown=0.7,
        mouthShrugLower=0.4,
        eyeLookDown=0.2,
        eyeBlink=0.15,
        mouthPress=0.2,
    ),
    "anger": both(
        browDown=0.9,
        eyeSquint=0.4,
        eyeWide=0.15,
        noseSneer=0.35,
        mouthPress=0.5,
        mouthFrown=0.3,
        mouthRollLower=0.1,
        jawForward=0.1,
    ),
    "fear": both(
        browInnerUp=0.85,
        browOuterUp=0.45,
        eyeWide=0.8,
        mouthStretch=0.6,
        jawOpen=0.25,
        mouthLowerDown=0.25,
    ),
    "surprise": both(browInnerUp=0.8, browOuterUp=0.9, eyeWide=0.8, jawOpen=0.55, mouthFunnel=0.1),
    "disgust": both(
        noseSneer=0.8,
        mouthUpperUp=0.6,
        browDown=0.5,
        cheekSquint=0.5,
        eyeSquint=0.4,
        mouthFrown=0.3,
        mouthShrugUpper=0.3,
    ),
    "contempt": merge(
        side("L", mouthSmile=0.45, mouthDimple=0.5, mouthPress=0.25, eyeSquint=0.1),
        {"mouthLeft": 0.15},
    ),
}

OTHER_EXPRESSIONS = {
    "laugh": both(
        mouthSmile=1.0,
        jawOpen=0.5,
        cheekSquint=0.8,
        eyeSquint=0.6,
        eyeBlink=0.3,
        mouthUpperUp=0.3,
        mouthLowerDown=0.3,
    ),
    "grin_teeth": both(
        mouthSmile=0.9,
        mouthStretch=0.3,
        mouthUpperUp=0.45,
        mouthLowerDown=0.45,
        cheekSquint=0.5,
        jawOpen=0.05,
    ),
    "polite_smile": both(mouthSmile=0.5, mouthPress=0.2),
    "pout": both(mouthPucker=0.6, mouthShrugLower=0.6, mouthFrown=0.3, browInnerUp=0.3),
    "worried": both(browInnerUp=0.9, browDown=0.2, mouthStretch=0.3, mouthPress=0.3),
    "pain": both(
        eyeBlink=0.7,
        eyeSquint=0.8,
        browDown=0.8,
        noseSneer=0.5,
        mouthStretch=0.6,
        mouthUpperUp=0.4,
        cheekSquint=0.6,
        jawOpen=0.1,
    ),
    "concentration": both(browDown=0.5, eyeSquint=0.3, mouthPress=0.4, mouthRollLower=0.2),
    "scream": both(
        jawOpen=1.0,
        eyeWide=0.7,
        browInnerUp=0.8,
        browOuterUp=0.6,
        mouthStretch=0.6,
        mouthUpperUp=0.3,
    ),
    "yawn": both(jawOpen=1.0, eyeBlink=0.8, browInnerUp=0.3, mouthFunnel=0.2, mouthStretch=0.2),
    "sleepy": both(eyeBlink=0.6, eyeLookDown=0.2, browInnerUp=0.15),
    "kiss": both(mouthPucker=1.0, mouthFunnel=0.3, eyeBlink=0.5),
    "cheeks_puffed": both(cheekPuff=1.0, mouthPress=0.3, mouthRollUpper=0.1),
    "determined": both(
        browDown=0.6, eyeSquint=0.3, mouthPress=0.6, mouthShrugLower=0.4, jawForward=0.15
    ),
    "awe": both(browInnerUp=0.6, browOuterUp=0.5, eyeWide=0.4, jawOpen=0.3, mouthFunnel=0.2),
    "lips_sucked_in": both(mouthRollLower=0.9, mouthRollUpper=0.9, mouthPress=0.3),
    "sneer_snarl": both(
        noseSneer=1.0,
        mouthUpperUp=0.9,
        browDown=0.7,
        eyeSquint=0.5,
        cheekSquint=0.4,
        mouthStretch=0.2,
    ),
    "blow_out": both(cheekPuff=0.6, mouthFunnel=0.6, mouthPucker=0.4, jawOpen=0.05),
    "grimace": both(
        mouthStretch=0.9,
        mouthLowerDown=0.5,
        mouthUpperUp=0.4,
        eyeSquint=0.5,
        browDown=0.4,
        noseSneer=0.2,
        jawOpen=0.05,
    ),
    "bored": both(eyeBlink=0.35, mouthShrugLower=0.2, mouthPress=0.2, eyeLookDown=0.15),
}

# Single FACS action units and classic combinations (ARKit approximations).
FACS = {
    "au01_inner_brow_raiser": both(browInnerUp=1.0),
    "au02_outer_brow_raiser": both(browOuterUp=1.0),
    "au01_02_brows_raised": both(browInnerUp=0.9, browOuterUp=0.9),
    "au04_brow_lowerer": both(browDown=1.0),
    "au01_04_brows_knit_raised": both(browInnerUp=0.8, browDown=0.6),
    "au05_upper_lid_raiser": both(eyeWide=1.0),
    "au06_cheek_raiser": both(cheekSquint=1.0, eyeSquint=0.3),
    "au07_lid_tightener": both(eyeSquint=1.0),
    "au09_nose_wrinkler": both(noseSneer=1.0, browDown=0.3),
    "au10_upper_lip_raiser": both(mouthUpperUp=1.0),
    "au12_lip_corner_puller": both(mouthSmile=1.0),
    "au06_12_duchenne_smile": both(mouthSmile=0.9, cheekSquint=0.8, eyeSquint=0.4),
    "au14_dimpler": both(mouthDimple=1.0),
    "au15_lip_corner_depressor": both(mouthFrown=1.0),
    "au16_lower_lip_depressor": both(mouthLowerDown=1.0, jawOpen=0.1),
    "au17_chin_raiser": both(mouthShrugLower=1.0),
    "au17_upper_lip_shrug": both(mouthShrugUpper=1.0, mouthShrugLower=0.5),
    "au18_lip_pucker": both(mouthPucker=1.0),
    "au20_lip_stretcher": both(mouthStretch=1.0),
    "au22_lip_funneler": both(mouthFunnel=1.0, jawOpen=0.1),
    "au23_lip_tightener": both(mouthPress=0.6, mouthRollLower=0.3, mouthRollUpper=0.3),
    "au24_lip_pressor": both(mouthPress=1.0),
    "au25_lips_part": both(jawOpen=0.1, mouthLowerDown=0.3, mouthUpperUp=0.2),
    "au26_jaw_drop": both(jawOpen=0.5),
    "au27_mouth_stretch": both(jawOpen=1.0, mouthStretch=0.3),
    "au28_lip_suck_lower": both(mouthRollLower=1.0),
    "au28_lip_suck_upper": both(mouthRollUpper=1.0),
    "au29_jaw_thrust": both(jawForward=1.0),
    "au29_26_jaw_thrust_open": both(jawForward=0.7, jawOpen=0.4),
    "au33_cheek_blow": both(cheekPuff=0.8),
    "au43_eyes_closed": both(eyeBlink=1.0),
    "au45_half_blink": both(eyeBlink=0.5),
    "au04_07_glare": both(browDown=0.8, eyeSquint=0.7),
    "au09_10_disgust_core": both(noseSneer=0.7, mouthUpperUp=0.7, cheekSquint=0.3),
    "au15_17_sulk": both(mouthFrown=0.7, mouthShrugLower=0.8),
    "au20_26_fear_mouth": both(mouthStretch=0.8, jawOpen=0.4),
    "au01_02_05_alert": both(browInnerUp=0.6, browOuterUp=0.7, eyeWide=0.7),
    "au12_25_open_smile": both(mouthSmile=0.8, jawOpen=0.25, mouthLowerDown=0.2, cheekSquint=0.3),
}

# Visemes (after the Oculus/ARKit viseme sets).
VISEMES = {
    "viseme_AA": both(jawOpen=0.65, mouthLowerDown=0.2),
    "viseme_AE": both(jawOpen=0.45, mouthStretch=0.35, mouthLowerDown=0.2),
    "viseme_EH": both(jawOpen=0.35, mouthStretch=0.4, mouthUpperUp=0.1),
    "viseme_EE": both(jawOpen=0.15, mouthStretch=0.5, mouthSmile=0.3, mouthUpperUp=0.15),
    "viseme_IH": both(jawOpen=0.25, mouthStretch=0.3, mouthSmile=0.15),
    "viseme_OH": both(jawOpen=0.4, mouthFunnel=0.6, mouthPucker=0.2),
    "viseme_OO": both(jawOpen=0.1, mouthPucker=0.8, mouthFunnel=0.4),
    "viseme_WW": both(mouthPucker=1.0, mouthFunnel=0.2, jawOpen=0.05),
    "viseme_MBP": both(jawOpen=0.1, mouthClose=0.1, mouthPress=0.35, mouthRollLower=0.15),
    "viseme_FV": both(jawOpen=0.05, mouthRollLower=0.55, mouthUpperUp=0.3),
    "viseme_TH": both(jawOpen=0.15, mouthLowerDown=0.2, mouthStretch=0.1),
    "viseme_DD": both(jawOpen=0.2, mouthStretch=0.2, mouthLowerDown=0.1),
    "viseme_KK": both(jawOpen=0.25, mouthStretch=0.15),
    "viseme_CH": both(mouthFunnel=0.6, mouthPucker=0.3, jawOpen=0.1, mouthUpperUp=0.2),
    "viseme_SS": both(jawOpen=0.05, mouthStretch=0.4, mouthSmile=0.2, mouthLowerDown=0.1),
    "viseme_NN": both(jawOpen=0.15, mouthStretch=0.1),
    "viseme_RR": both(mouthFunnel=0.35, mouthPucker=0.25, jawOpen=0.1),
}

# One-sided poses; each is written for the left side and mirrored for the right.
ONE_SIDED = {
    "wink": merge(
        side("L", eyeBlink=1.0, cheekSquint=0.4, eyeSquint=0.3), side("L", mouthSmile=0.2)
    ),
    "brow_raise": side("L", browOuterUp=0.9, browInnerUp=0.5),
    "skeptical": merge(
        side("L", browOuterUp=0.8, browInnerUp=0.3), side("R", browDown=0.6, eyeSquint=0.3)
    ),
    "half_smile": side("L", mouthSmile=0.8, cheekSquint=0.4, mouthDimple=0.2),
    "sneer": merge(
        side("L", noseSneer=0.8, mouthUpperUp=0.6, cheekSquint=0.3), side("L", eyeSquint=0.2)
    ),
    "frown_one_side": side("L", mouthFrown=0.8, mouthStretch=0.2),
    "squint_one_eye": side("L", eyeSquint=0.8, cheekSquint=0.3, browDown=0.2),
    "mouth_to_side": {"mouthLeft": 0.8},
    "jaw_to_side": {"jawLeft": 0.7},
    "jaw_side_open": {"jawLeft": 0.5, "jawOpen": 0.35},
    "cheek_puff_one_side": merge(
        side("L", cheekPuff=0.9), both(mouthPress=0.2), {"mouthLeft": 0.2}
    ),
    "lip_corner_stretch": side("L", mouthStretch=0.8, mouthLowerDown=0.2),
    "upper_lip_raise_one_side": side("L", mouthUpperUp=0.8, noseSneer=0.3),
    "smirk": merge(
        side("L", mouthSmile=0.6, mouthDimple=0.3), {"mouthLeft": 0.3}, side("R", mouthPress=0.2)
    ),
}

# Eye looks: _L/_R are the subject's eyes, "left" is the subject's left.
LOOK = {
    "left": merge(side("L", eyeLookOut=1.0), side("R", eyeLookIn=1.0)),
    "right": merge(side("L", eyeLookIn=1.0), side("R", eyeLookOut=1.0)),
    "up": both(eyeLookUp=1.0, browOuterUp=0.15),
    "down": both(eyeLookDown=1.0, eyeBlink=0.25),
}


def build() -> dict[str, dict[str, float]]:
    poses: dict[str, dict[str, float]] = {"neutral": {}}
    for name, pose in EMOTIONS.items():
        for pct in (30, 60, 100):
            poses[f"{name}_{pct}"] = scale(pose, pct / 100)
    poses["contempt_R_100"] = mirror(EMOTIONS["contempt"])
    for name, pose in OTHER_EXPRESSIONS.items():
        poses[name] = pose
    for name, pose in FACS.items():
        poses[name] = pose
    for name, pose in VISEMES.items():
        poses[name] = pose
    for name, pose in ONE_SIDED.items():
        poses[f"{name}_L"] = pose
        poses[f"{name}_R"] = mirror(pose)
    for name, pose in LOOK.items():
        poses[f"look_{name}"] = pose
        poses[f"look_{name}_half"] = scale(pose, 0.5)
    for vertical in ("up", "down"):
        for horizontal in ("left", "right"):
            poses[f"look_{vertical}_{horizontal}"] = merge(
                scale(LOOK[vertical], 0.7), scale(LOOK[horizontal], 0.7)
            )
    poses["look_cross_eyed"] = both(eyeLookIn=0.9)
    return poses


def main() -> int:
    from fpc.core.rig.poses import PoseLibrary

    poses = build()
    col = {k: i for i, k in enumerate(KEY_NAMES)}
    weights = np.zeros((len(poses), len(KEY_NAMES)), dtype=np.float32)
    for i, pose in enumerate(poses.values()):
        for key, w in pose.items():
            if key not in col:
                raise SystemExit(f"unknown key {key!r}")
            weights[i, col[key]] = min(max(w, 0.0), 1.0)
    PoseLibrary(list(poses), KEY_NAMES, weights, "builtin").save(OUT)
    print(f"wrote {len(poses)} poses over {len(KEY_NAMES)} keys to {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
