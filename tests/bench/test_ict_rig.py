"""bench/ict_rig.py's rig of another topology: ARKit's 52 names, new vertices, no marks."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))


def test_arkit_names_of_ict_keys():
    pytest.importorskip("bpy")
    from ict_rig import arkit_name

    assert arkit_name("eyeBlink_L") == "eyeBlinkLeft"
    assert arkit_name("mouthSmile_R") == "mouthSmileRight"
    assert arkit_name("jawLeft") == "jawLeft" and arkit_name("mouthPucker") == "mouthPucker"


def test_the_arkit_rig_has_arkits_52_keys_on_another_topology(clean_scene, shared_data):
    import ict_rig

    npz = ict_rig.find_npz(shared_data)
    if npz is None:
        pytest.skip("no ICT-FaceKit npz in the shared data")
    obj = ict_rig.build_arkit_rig(npz)
    blocks = obj.data.shape_keys.key_blocks
    names = [b.name for b in blocks[1:]]
    assert len(names) == 52 and len(set(names)) == 52
    assert {"browInnerUp", "cheekPuff", "tongueOut", "eyeBlinkLeft", "jawOpen"} <= set(names)
    assert not any(n.endswith(("_L", "_R")) for n in names)
    assert len(obj.data.vertices) > 3 * len(np.load(npz)["neutral"])  # subdivided once
    assert "fpc_landmark" not in obj.data.attributes  # a user's rig comes unmarked

    def moved(name: str) -> float:
        co = np.empty(len(obj.data.vertices) * 3, np.float32)
        blocks[name].data.foreach_get("co", co)
        base = np.empty_like(co)
        blocks[0].data.foreach_get("co", base)
        return float(np.abs(co - base).max())

    assert moved("tongueOut") == 0.0
    assert moved("jawOpen") > 0.01 and moved("browInnerUp") > 0.002  # metres
    assert [o.name for o in clean_scene.objects] == ["ARKitHead"]
