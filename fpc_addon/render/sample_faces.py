"""More faces for the landmark model: sample-head identities rendered next to the model.

The landmark (motion) model is unsupervised: it needs faces that move, not the user's
shape keys. Trained on one or a few rigs, its keypoints follow expressions well on those
faces and poorly on faces unlike them (a darker skin, another face shape); on the sample
rig, adding 15 sample-head faces to six training identities lowered held-out eq. 11 from
0.28 / 0.26 / 0.25 to 0.20 / 0.23 / 0.23 at 500 steps (``docs/motion_model.md``). This
module renders such faces once, headless, into a resumable dataset beside the model.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

SEED = 1  # another seed than the demo's sample rig (0), so the faces are new ones
SAMPLES = 60
SIZE = 128


def sample_faces_dir(model_path: str | Path, count: int) -> Path:
    """Where ``count`` sample faces for the model at ``model_path`` are kept."""
    model_path = Path(model_path)
    return model_path.with_name(f"{model_path.stem}_sample_faces_{count}")


def render_sample_faces(
    folder: str | Path,
    count: int,
    progress: Callable[[int, int, str], None] | None = None,
) -> Path:
    """Render ``count`` sample-head identities (a rig of ``count + 1`` without its mean
    face) x ``SAMPLES`` built-in poses at ``SIZE`` px into ``folder/renders``; resumes a
    partial render. Opens a new file in Blender: meant for the background worker."""
    import bpy

    from ..bpy_io.sample_rig import save_sample_rig
    from .dataset import DatasetRender, DatasetSettings

    if count < 1:
        raise ValueError(f"sample faces must be at least 1, not {count}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    blend = folder / "sample_faces.blend"
    if not blend.is_file():
        save_sample_rig(blend, identities=count + 1, seed=SEED)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    names = [f"FPC_Head_{i:02d}" for i in range(1, count + 1)]
    settings = DatasetSettings(
        out_dir=str(folder / "renders"),
        samples=SAMPLES,
        size=SIZE,
        engine="workbench",
        seed=SEED,
        identities=names,
        target=names[0],
        overwrite=True,  # FPC's own cache: one rendered by an older FPC is rendered again
    )
    job = DatasetRender(bpy.context.scene, settings)
    if job.done < job.total:
        job.run(progress)
    return Path(job.out_dir)
