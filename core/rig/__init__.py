"""What the artist brings: a rig's shape keys, halves and mirror pairs, pose libraries with
the Sec. 4.3 augmentation, and the rendered training-data folder."""
