"""The embedded default rig: a procedural head with 53 ARKit shape keys and several
identities, built from code alone (mesh, keys, identities)."""
