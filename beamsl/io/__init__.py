"""Scene files: reading and validating them (one JSON Schema)."""
