"""Rendering with Blender: identity rigs in shape-key poses with exact projected landmarks,
the training-data render job and the extra sample faces of the landmark model."""
