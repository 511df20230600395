"""The method itself, in pure Python (numpy, torch, OpenCV; never bpy).

Subpackages, from the bottom up: ``common`` (shared facts and plumbing), ``rig`` (rigs,
pose libraries, datasets), ``sample_head`` (the embedded procedural head), ``take``
(recorded video to face crops and landmarks), ``motion`` (the landmark model of Sec. 4),
``expression`` (features, encoder and matching of Sec. 5.1), ``solve`` (keyframes,
proposals, Gaussian process, export of Sec. 5.2) and ``pipeline`` (the steps every entry
point calls). See docs/architecture.md.
"""
