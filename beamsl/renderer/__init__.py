"""Rendering: scene data (beams, camera, medium, textures), binning and culling, binding a
shader to a scene, the OpenCL and interpreter backends, ``render()``."""
