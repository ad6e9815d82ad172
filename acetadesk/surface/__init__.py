"""Meshes and the surface filter of Weidert, Andress et al.: segmentation mesh in, printable shell out."""
