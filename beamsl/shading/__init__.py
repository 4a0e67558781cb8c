"""Shading surfaces: the occluders a camera sees, lit by the scene's lights through the
medium."""
