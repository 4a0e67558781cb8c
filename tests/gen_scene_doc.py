"""Regenerate the key table of docs/scene-file.md from the scene schema.

    python tests/gen_scene_doc.py            # rewrite the table in place
    python tests/gen_scene_doc.py --check    # exit 1 if the table is stale

Only the text between the ``<!-- keys:begin -->`` / ``<!-- keys:end -->`` markers is
replaced; the prose around it is written by hand.  tests/test_scene_schema.py checks that
the committed table is the one the schema gives.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from beamsl.io.scene_schema import key_table  # noqa: E402

DOC = ROOT / "docs" / "scene-file.md"
_BLOCK = re.compile(r"(<!-- keys:begin[^>]*-->\n)(.*?)(<!-- keys:end -->)", re.S)


def current_table(text: str) -> str:
    """The table now between the markers of ``text``."""
    m = _BLOCK.search(text)
    if m is None:
        raise SystemExit(f"{DOC}: no <!-- keys:begin --> ... <!-- keys:end --> block")
    return m.group(2).strip("\n")


def regenerated(text: str) -> str:
    """``text`` with the table between the markers replaced by the schema's."""
    current_table(text)
    return _BLOCK.sub(lambda m: m.group(1) + key_table() + "\n" + m.group(3), text, count=1)


def main(argv: list[str]) -> int:
    text = DOC.read_text(encoding="utf-8")
    new = regenerated(text)
    if "--check" in argv:
        if new != text:
            print(f"{DOC}: the key table is stale; run python tests/gen_scene_doc.py",
                  file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
