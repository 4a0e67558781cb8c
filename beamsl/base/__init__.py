"""Layer 0, read by every stage: diagnostics and BeamslError, reading user files (caps,
confined mode), atomic writes and signals, cache and resource paths, image files."""
