"""Regenerate the measured tables of docs/numerics.md from tests/numerics_cases.py.

    python tests/gen_numerics_doc.py            # rewrite the tables in place
    python tests/gen_numerics_doc.py --check    # exit 1 if the case lists are stale

Only the text between the ``<!-- NAME:begin -->`` / ``<!-- NAME:end -->`` markers is
replaced; the policy text around the tables is written by hand. The test suite checks that
the committed tables list exactly the cases defined (names, not the measured numbers,
which depend on the OpenCL device).
"""
from __future__ import annotations

import math
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for _p in (ROOT, HERE):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import numerics_cases as nc  # noqa: E402

DOC = ROOT / "docs" / "numerics.md"
_ROW_NAME = re.compile(r"^\| `([^`]+)` \|", re.M)


def _num(x: float | None) -> str:
    if x is None:
        return "-"
    if x == 0:
        return "0"
    if math.isinf(x):
        return "inf"
    return f"{x:.2g}"


def _signed(x: float | None) -> str:
    if x is None:
        return "-"
    return "0" if x == 0 else f"{x:+.2g}"


def case_table() -> str:
    """The case table, measuring every case (both backends)."""
    head = ("| case | group | scene | policy | exact answer | kernel tol | kernel vs interp "
            "| interp vs exact (tol) | kernel vs exact | energy bias "
            "| sample vs exact (tol) | geometry vs exact |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for c in nc.CASES:
        m = nc.measure(c)
        exact = c.exact_label or "-"
        ie = "-" if m.interp_exact is None else f"{_num(m.interp_exact)} ({_num(c.exact_tol)})"
        se = "-" if m.sample_exact is None else f"{_num(m.sample_exact)} ({_num(c.sample_tol)})"
        rows.append(f"| `{c.name}` | {c.group} | {c.what} | {c.policy} | {exact} | "
                    f"{_num(c.kernel_tol)} | {_num(m.kernel_interp)} | {ie} | "
                    f"{_num(m.kernel_exact)} | {_signed(m.energy_bias)} | {se} | "
                    f"{_num(m.geometry_exact)} |")
    return head + "\n".join(rows) + "\n"


def bias_table() -> str:
    """The 1/sin(theta) table (one 1x1 render per kernel, backend and angle)."""
    head = ("| theta (rad) | 1/sin(theta) | inv_sin_theta (Epan.) | inv_sin_theta (box) "
            "| Eq. 3 unbounded / exact (Epan.) | render / exact (Epan.) "
            "| sample / exact (Epan.) | sample / exact (box) | kernel vs interp |\n"
            "|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for a in nc.BIAS_ANGLES:
        r = nc.bias_row(a)
        inv = "inf" if math.isinf(r.inv_sin) else f"{r.inv_sin:.4g}"
        eq3 = "inf" if math.isinf(r.eq3_over_exact) else f"{r.eq3_over_exact:.4g}"
        rows.append(f"| {a:.3g} | {inv} | {r.inv_sin_epa:.4g} | {r.inv_sin_box:.4g} | {eq3} | "
                    f"{r.render_over_exact:.6f} | {r.epa_over_exact:.6f} | "
                    f"{r.box_over_exact:.6f} | {_num(r.kernel_vs_interp)} |")
    return head + "\n".join(rows) + "\n"


def rejection_table() -> str:
    head = "| check | bad input | error message matches |\n|---|---|---|\n"
    rows = [f"| `{r.name}` | {r.what} | `{r.message}` |" for r in nc.REJECTIONS]
    return head + "\n".join(rows) + "\n"


def _section(text: str, name: str) -> str:
    m = re.search(rf"<!-- {name}:begin -->\n(.*?)<!-- {name}:end -->", text, re.S)
    if m is None:
        raise SystemExit(f"{DOC}: markers for '{name}' are missing")
    return m.group(1)


def _replace(text: str, name: str, body: str) -> str:
    _section(text, name)
    return re.sub(rf"(<!-- {name}:begin -->\n).*?(<!-- {name}:end -->)",
                  lambda m: m.group(1) + body + m.group(2), text, flags=re.S)


def case_names(text: str) -> list[str]:
    """Case names, in order, of the committed case table."""
    return _ROW_NAME.findall(_section(text, "cases"))


def rejection_names(text: str) -> list[str]:
    return _ROW_NAME.findall(_section(text, "rejections"))


def bias_angles(text: str) -> int:
    return len(re.findall(r"^\| [0-9.e+-]+ \|", _section(text, "bias"), re.M))


def main(argv: list[str]) -> int:
    text = DOC.read_text()
    if "--check" in argv:
        stale = (case_names(text) != [c.name for c in nc.CASES]
                 or rejection_names(text) != [r.name for r in nc.REJECTIONS]
                 or bias_angles(text) != len(nc.BIAS_ANGLES))
        print(f"{DOC}: {'stale' if stale else 'up to date'}")
        return int(stale)
    from beamsl.renderer.opencl import get_context
    device = get_context().devices[0].name.strip()
    text = _replace(text, "device", f"Measured on: {device} (float32 kernel), NumPy float64 "
                                    "interpreter.\n")
    text = _replace(text, "cases", case_table())
    text = _replace(text, "bias", bias_table())
    text = _replace(text, "rejections", rejection_table())
    DOC.write_text(text)
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
