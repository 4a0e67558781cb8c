"""Making beams: a spot light through a medium box."""
