"""From latent codes to shape-key weights (Sec. 5.2): keyframes, library proposals, the
Gaussian-process solve and weight export (CSV, JSON)."""
