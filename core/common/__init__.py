"""Shared facts and plumbing of every core package: the iBUG-68 landmark layout and the
four facial regions, lazy optional imports, versioned atomic files, progress and
cancellation, PNG images, temporal smoothing."""
