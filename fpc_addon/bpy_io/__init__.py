"""Blender data <-> plain arrays: rigs and shape keys, landmark vertices, pose libraries from
Actions, shape-key F-curves, scene time, the sample rig as objects."""
