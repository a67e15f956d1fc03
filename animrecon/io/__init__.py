"""Artifacts (HDF5/PLY) and foreign formats. Knows nothing of optimisation."""
