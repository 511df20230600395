"""Scene settings of the training-data step, stored as ``bpy.types.Scene.fpc_dataset``.

Target rig, identities and pose library come from the rig step (``Scene.fpc_rig``);
these are the render and augmentation parameters. A running render is the ``dataset``
job of ``fpc_addon.jobs.registry`` (not saved with the file).
"""

from __future__ import annotations

import bpy

from ..render.dataset import DatasetSettings


class FPC_PG_dataset(bpy.types.PropertyGroup):
    """Where and how the training images are rendered."""

    output_dir: bpy.props.StringProperty(
        name="Output Folder",
        description="Dataset folder (manifest.json, poses.npy, images/); // is the .blend's folder",
        default="//fpc_dataset",
        subtype="DIR_PATH",
    )
    samples: bpy.props.IntProperty(
        name="Samples",
        description="Augmented poses S; each is rendered on every identity",
        default=2000,
        min=1,
        soft_max=10000,
    )
    size: bpy.props.IntProperty(
        name="Size",
        description="Image side in pixels",
        default=256,
        min=32,
        max=4096,
        subtype="PIXEL",
    )
    engine: bpy.props.EnumProperty(
        name="Engine",
        items=(
            ("workbench", "Workbench", "Fast: studio light and material colours"),
            ("cycles", "Cycles", "Path traced on the CPU with two lights (slower)"),
        ),
        default="workbench",
    )
    cycles_samples: bpy.props.IntProperty(
        name="Cycles Samples",
        description="Samples per pixel (Cycles)",
        default=16,
        min=1,
        soft_max=256,
    )
    seed: bpy.props.IntProperty(name="Seed", description="Augmentation seed", default=0, min=0)
    noise: bpy.props.FloatProperty(
        name="Noise",
        description="Uniform noise added to every used weight, U(-noise, noise)",
        default=0.15,
        min=0.0,
        max=1.0,
    )
    mirror_probability: bpy.props.FloatProperty(
        name="Mirror Probability",
        description="Chance that each of the two source poses is mirrored left/right",
        default=0.5,
        min=0.0,
        max=1.0,
        subtype="FACTOR",
    )
    overwrite: bpy.props.BoolProperty(
        name="Overwrite",
        description="Replace a dataset made with other parameters (only its own files)",
        default=False,
    )

    def to_settings(
        self,
        target: str | None,
        identities: list[str] | None,
        poses: str,
    ) -> DatasetSettings:
        """The job parameters; target/identities/poses come from the rig step."""
        return DatasetSettings(
            out_dir=self.output_dir,
            samples=self.samples,
            size=self.size,
            engine=self.engine,
            seed=self.seed,
            noise=self.noise,
            mirror_probability=self.mirror_probability,
            poses=poses,
            identities=identities,
            target=target,
            overwrite=self.overwrite,
            cycles_samples=self.cycles_samples,
        )


CLASSES = (FPC_PG_dataset,)


def register_properties() -> None:
    bpy.types.Scene.fpc_dataset = bpy.props.PointerProperty(type=FPC_PG_dataset)


def unregister_properties() -> None:
    del bpy.types.Scene.fpc_dataset
