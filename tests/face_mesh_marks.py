"""``needs_mediapipe``: the mark of tests that run the face mesh (MediaPipe), skipped where
it is not installed."""

from __future__ import annotations

import pytest

from fpc.core.take import face_mesh


def have_mediapipe() -> bool:
    """Whether this Python can load the face mesh."""
    try:
        face_mesh._load_face_mesh()
    except face_mesh.FaceMeshUnavailable:
        return False
    return True


needs_mediapipe = pytest.mark.skipif(not have_mediapipe(), reason="mediapipe not installed")
