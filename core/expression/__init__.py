"""Expression matching (Sec. 5.1, 5.3): keypoint features of faces, the identity-free
encoder and its training, latent-space matching and eq. 11."""
