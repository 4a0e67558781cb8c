"""Test configuration: the repository root on sys.path (for benchmarks.peers) and the
tests folder (for the shared reference and helper modules)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for p in (ROOT, ROOT / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

# In CI the property tests run a fixed, derandomised set of examples, so a landing is never
# decided by which random examples hypothesis happened to draw; locally they explore.
if os.environ.get("CI"):
    from hypothesis import settings
    settings.register_profile("ci", derandomize=True, database=None)
    settings.load_profile("ci")
