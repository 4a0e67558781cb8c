"""Curve and point files from production tools, read for the emitters of the beam
generator (beamsl.generation.emitters): polylines as ``CurveData`` (CSR form) and point
sets as ``PointData``.

Formats: OBJ (``v``/``l``/``p`` records as Houdini and Blender write them), USD through
usd-core (``UsdGeom.BasisCurves`` and ``UsdGeom.Points`` prims, in world space, cubic
curves evaluated into polylines of CUBIC_SAMPLES points a segment), JSON and CSV.

Every read goes through a ``FileAccess``; every bad file is a BeamslError naming it as
given (with ``:line`` for OBJ and CSV, ``:/prim/path`` for USD).  In confined mode a USD
file may name other layers (sublayers, references, payloads) only by relative paths to
files inside the allowed folders: each is checked before it is opened, and value clips
(whose files USD opens while reading values) are refused outright.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.inputs import UNCONFINED, FileAccess, MiB, check_file, read_limited, shown_path
from ..base.values import is_real, shown
from ..renderer.budget import check_allocation

MAX_CURVE_FILE_BYTES = 256 * MiB   # one curve or point file (with its USD layers)
MAX_VERTICES = 2 ** 31 - 1         # particle elements are int32 on the device
CURVE_FORMATS = ("obj", "usd", "usda", "usdc", "json", "csv")
CUBIC_SAMPLES = 8                  # polyline points per cubic USD segment
USD_FORMATS = ("usd", "usda", "usdc")

_CSV_COLUMNS = ("x", "y", "z", "curve", "width", "r", "g", "b", "nx", "ny", "nz")
_CURVE_KEYS = ("curves", "widths", "colors")
_POINT_KEYS = ("points", "normals", "widths", "colors")
_OBJ_IGNORED = frozenset(("vt", "vn", "vp", "f", "fo", "s", "o", "g", "mg", "usemtl",
                          "mtllib", "maplib", "usemap", "lod", "bevel", "c_interp",
                          "d_interp", "shadow_obj", "trace_obj"))
_OBJ_FREEFORM = frozenset(("cstype", "deg", "bmat", "step", "curv", "curv2", "surf", "parm",
                           "trim", "hole", "scrv", "sp", "end", "con", "ctech", "stech"))


class WrongContent(BeamslError):
    """A file that holds another kind of geometry than was asked for: ``held`` names it
    ("points", "curves" or "mesh"), so a caller can say which to ask for instead."""

    def __init__(self, message: str, where: str | None, held: str):
        super().__init__(message, where)
        self.held = held

    def __reduce__(self) -> tuple:
        return (type(self), (self.message, self.where, self.held))


@dataclass(eq=False)
class CurveData:
    """Polylines in CSR form: curve ``k`` has vertices ``offsets[k]:offsets[k+1]``.
    ``width`` (M,) and ``color`` (M, 3) are per vertex, None where the file gives none."""

    vertices: np.ndarray
    offsets: np.ndarray
    width: np.ndarray | None = None
    color: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.offsets) - 1


@dataclass(eq=False)
class PointData:
    """Points (M, 3) with optional per-point ``normals`` (M, 3), ``width`` (M,) and
    ``color`` (M, 3)."""

    points: np.ndarray
    normals: np.ndarray | None = None
    width: np.ndarray | None = None
    color: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points)


# ------------------------------------------------------------------ shared checks

def numbers_array(value: Any, label: str, where: str | None, tail: tuple[int, ...] = (),
                  fast: bool = False) -> np.ndarray:
    """A list (of lists) of finite numbers as a float64 array of shape (n, *tail); a
    BeamslError naming ``label`` and the index at fault otherwise.  ``fast``: ``value``
    came from JSON text holding no ``true``/``false``, so NumPy may judge the types."""
    if fast and isinstance(value, list):
        try:
            arr = np.array(value)
        except (ValueError, TypeError, OverflowError):
            arr = None
        if arr is not None and arr.dtype.kind in "iuf" and arr.shape[1:] == tail \
                and arr.ndim == 1 + len(tail):
            out = arr.astype(np.float64)
            if np.isfinite(out).all():
                return out
    _walk(value, label, where, tail, 0)
    if len(value) == 0:
        return np.zeros((0,) + tail)
    return np.array(value, dtype=np.float64).reshape((len(value),) + tail)


def _walk(value: Any, path: str, where: str | None, tail: tuple[int, ...], depth: int) -> None:
    if depth == len(tail) + 1:
        if not is_real(value):
            raise BeamslError(f"'{path}' must be a number, got {shown(value)}", where)
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            raise BeamslError(f"'{path}' is not finite ({shown(value)})", where)
        return
    if not isinstance(value, (list, tuple, np.ndarray)):
        want = "a list" if depth == 0 else f"{tail[depth - 1]} numbers"
        raise BeamslError(f"'{path}' must be {want}, got {shown(value)}", where)
    if depth > 0 and len(value) != tail[depth - 1]:
        raise BeamslError(f"'{path}' must be {tail[depth - 1]} numbers, got {len(value)}",
                          where)
    for i, item in enumerate(value):
        _walk(item, f"{path}[{i}]", where, tail, depth + 1)


def _first_bad(arr: np.ndarray) -> int | None:
    """The first row of ``arr`` holding a non-finite number, or None."""
    ok = np.isfinite(arr.reshape(len(arr), -1)).all(axis=1)
    return None if ok.all() else int(np.flatnonzero(~ok)[0])


def _time(time_code: object, where: str) -> float | None:
    if time_code is None:
        return None
    if not is_real(time_code) or not math.isfinite(float(time_code)):  # type: ignore[arg-type]
        raise BeamslError(f"'time_code' must be a finite number or None, got "
                          f"{shown(time_code)}", where)
    return float(time_code)  # type: ignore[arg-type]


def _source(path: str | os.PathLike[str], access: FileAccess, where: str | None,
            what: str) -> tuple[Path, str, str]:
    """(the path to open, the name for messages, the format) of a curve or point file."""
    name = where if where is not None else str(path)
    full = access.check(path, what, name)
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in CURVE_FORMATS:
        raise BeamslError(f"{what}: unknown format '.{suffix}' (beamsl reads "
                          f"{', '.join('.' + f for f in CURVE_FORMATS)})", name)
    return full, name, suffix


def _read(full: Path, name: str, what: str) -> bytes:
    try:
        data = read_limited(full, MAX_CURVE_FILE_BYTES, what)
    except BeamslError as err:
        raise BeamslError(err.message, name) from None  # the name as given, not resolved
    if not data.strip():
        raise BeamslError(f"{what} is empty", name)
    return data


def _text(data: bytes) -> str:
    return data.decode("utf-8-sig", errors="replace")


def _offsets(counts: Sequence[int]) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(np.asarray(counts, dtype=np.int64))]).astype(
        np.int64)


def _check_size(n: int, what: str, where: str) -> None:
    if n > MAX_VERTICES:
        raise BeamslError(f"the file holds {n} {what}; the limit is {MAX_VERTICES}", where)


# ------------------------------------------------------------------ OBJ

@dataclass
class _Obj:
    vertices: np.ndarray
    colors: np.ndarray | None            # (V, 3), NaN rows for vertices without colour
    lines: list[tuple[int, list[int]]]   # (line number, 0-based vertex indices)
    points: list[tuple[int, list[int]]]
    faces: int


def _obj_records(text: str) -> Iterator[tuple[int, list[str]]]:
    """(line number, words) of each OBJ record: comments cut, ``\\`` continuations joined."""
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        start = i
        words: list[str] = []
        while True:
            line = lines[i]
            i += 1
            k = line.find("#")
            if k >= 0:
                line = line[:k]
            line = line.rstrip()
            more = line.endswith("\\")
            words += (line[:-1] if more else line).split()
            if not more or i >= len(lines):
                break
        if words:
            yield start + 1, words


def _obj_number(word: str, where: str) -> float:
    try:
        x = float(word)
    except ValueError:
        raise BeamslError(f"'v' record: {shown_path(word)} is not a number", where) from None
    if not math.isfinite(x):
        raise BeamslError(f"'v' record: {shown_path(word)} is not finite", where)
    return x


def _parse_obj(data: bytes, name: str) -> _Obj:
    coords: list[float] = []
    colors: list[tuple[float, float, float] | None] = []
    lines: list[tuple[int, list[int]]] = []
    points: list[tuple[int, list[int]]] = []
    pending: list[tuple[int, str, list[int]]] = []  # positive indices checked at the end
    faces = 0
    for lineno, words in _obj_records(_text(data)):
        where = f"{name}:{lineno}"
        key = words[0]
        if key == "v":
            nums = [_obj_number(w, where) for w in words[1:]]
            if len(nums) not in (3, 4, 6):
                raise BeamslError(f"a 'v' record holds x y z (and an optional w, or r g b), "
                                  f"got {len(nums)} numbers", where)
            coords += nums[:3]
            colors.append((nums[3], nums[4], nums[5]) if len(nums) == 6 else None)
        elif key in ("l", "p"):
            count = len(colors)
            refs: list[int] = []
            for w in words[1:]:
                head = w.split("/", 1)[0]
                try:
                    j = int(head)
                except ValueError:
                    raise BeamslError(f"'{key}' record: {shown_path(w)} is not a vertex "
                                      "index", where) from None
                if j == 0:
                    raise BeamslError(f"'{key}' record: vertex index 0 (OBJ counts from 1)",
                                      where)
                if j < 0:  # relative to the vertices read so far
                    if -j > count:
                        raise BeamslError(f"'{key}' record: vertex index {j} reaches before "
                                          f"the first vertex ({count} read so far)", where)
                    j = count + j
                else:
                    j -= 1
                refs.append(j)
            if key == "l" and len(refs) < 2:
                raise BeamslError(f"an 'l' record needs at least 2 vertices, got {len(refs)}",
                                  where)
            if key == "p" and not refs:
                raise BeamslError("a 'p' record needs at least 1 vertex", where)
            (lines if key == "l" else points).append((lineno, refs))
            pending.append((lineno, key, refs))
        elif key in _OBJ_FREEFORM:
            raise BeamslError(f"free-form OBJ geometry ('{shown_path(key)[1:-1]}' records) "
                              "is not read; export the curves as polylines ('l' records)",
                              where)
        elif key in _OBJ_IGNORED:
            faces += key in ("f", "fo")
        else:
            raise BeamslError(f"unknown OBJ record {shown_path(key)}", where)
    n = len(colors)
    _check_size(n, "vertices", name)
    for lineno, key, refs in pending:
        bad = [j for j in refs if j >= n]
        if bad:
            raise BeamslError(f"'{key}' record: vertex index {bad[0] + 1} is out of range "
                              f"(the file has {n} vertices)", f"{name}:{lineno}")
    verts = np.array(coords, dtype=np.float64).reshape(n, 3)
    col = None
    if any(c is not None for c in colors):
        col = np.array([c if c is not None else (np.nan,) * 3 for c in colors],
                       dtype=np.float64).reshape(n, 3)
    return _Obj(verts, col, lines, points, faces)


def _obj_colors(obj: _Obj, used: np.ndarray) -> np.ndarray | None:
    """The colours of vertices ``used`` when every one of them has one."""
    if obj.colors is None:
        return None
    c = obj.colors[used]
    return None if np.isnan(c).any() else c


def _obj_curves(data: bytes, name: str) -> CurveData:
    obj = _parse_obj(data, name)
    if not obj.lines:
        if obj.points or obj.faces:
            held = "points ('p' records)" if obj.points else f"{obj.faces} faces (a mesh)"
            raise WrongContent(f"the file holds no curves ('l' records); it holds {held}",
                               name, "points" if obj.points else "mesh")
        raise WrongContent(f"the file holds no curves ('l' records), only "
                           f"{len(obj.vertices)} vertices (a point set)", name, "points")
    curves: list[list[int]] = []
    for _, refs in obj.lines:
        # Blender writes a curve as 2-vertex records, each starting where the last ended
        if curves and curves[-1][-1] == refs[0]:
            curves[-1].extend(refs[1:])
        else:
            curves.append(list(refs))
    used = np.array([j for c in curves for j in c], dtype=np.int64)
    _check_size(len(used), "curve vertices", name)
    return CurveData(obj.vertices[used], _offsets([len(c) for c in curves]), None,
                     _obj_colors(obj, used))


def _obj_points(data: bytes, name: str) -> PointData:
    obj = _parse_obj(data, name)
    if obj.points:
        used = np.array([j for _, refs in obj.points for j in refs], dtype=np.int64)
    elif obj.lines:
        raise WrongContent("the file holds curves ('l' records), not points ('p' records)",
                           name, "curves")
    elif obj.faces:
        raise WrongContent(f"the file holds {obj.faces} faces (a mesh), not points", name,
                           "mesh")
    else:  # a bare vertex list is a point cloud
        used = np.arange(len(obj.vertices))
    if not len(used):
        raise BeamslError("the file holds no points", name)
    return PointData(obj.vertices[used], None, None, _obj_colors(obj, used))


# ------------------------------------------------------------------ JSON

def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not a finite number")


def _json(data: bytes, name: str, keys: tuple[str, ...], main: str, other: str
          ) -> tuple[dict[str, Any], bool]:
    try:
        doc = json.loads(_text(data), parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise BeamslError(f"invalid JSON: {err.msg}", f"{name}:{err.lineno}:{err.colno}"
                          ) from None
    except (ValueError, RecursionError) as err:
        raise BeamslError(f"invalid JSON: {err}", name) from None
    if not isinstance(doc, dict):
        raise BeamslError(f"a {main} file holds one JSON object with '{main}', got "
                          f"{type(doc).__name__}", name)
    if main not in doc:
        if other in doc:
            raise WrongContent(f"the file holds '{other}', not '{main}'", name, other)
        raise BeamslError(f"missing key '{main}'", name)
    unknown = [k for k in doc if k not in keys]
    if unknown:
        raise BeamslError(f"unknown key {shown_path(unknown[0])} (known: "
                          f"{', '.join(keys)})", name)
    return doc, b"true" not in data and b"false" not in data


def curves_from_lists(curves: Any, widths: Any, colors: Any, where: str | None,
                      fast: bool = False, prefix: str = "") -> CurveData:
    """CurveData from nested lists: ``curves[k][j]`` = [x, y, z], ``widths[k][j]``,
    ``colors[k][j]`` = [r, g, b] (the last two optional); errors name ``prefix`` and the
    key and index at fault."""
    if not isinstance(curves, (list, tuple)):
        raise BeamslError(f"'{prefix}curves' must be a list of curves, got {shown(curves)}",
                          where)
    if not curves:
        raise BeamslError(f"'{prefix}curves' holds no curves", where)
    parts = [numbers_array(c, f"{prefix}curves[{k}]", where, (3,), fast)
             for k, c in enumerate(curves)]
    counts = [len(p) for p in parts]
    _check_size(sum(counts), "curve vertices", where or "")
    out = []
    for key, value, tail in (("widths", widths, ()), ("colors", colors, (3,))):
        if value is None:
            out.append(None)
            continue
        label = f"{prefix}{key}"
        if not isinstance(value, (list, tuple)) or len(value) != len(curves):
            raise BeamslError(f"'{label}' must be a list of {len(curves)} lists (one a "
                              f"curve), got {shown(value)}", where)
        per = []
        for k, item in enumerate(value):
            arr = numbers_array(item, f"{label}[{k}]", where, tail, fast)
            if len(arr) != counts[k]:
                raise BeamslError(f"'{label}[{k}]' must hold {counts[k]} values (one a "
                                  f"vertex of curve {k}), got {len(arr)}", where)
            per.append(arr)
        out.append(np.concatenate(per))
    return CurveData(np.concatenate(parts), _offsets(counts), out[0], out[1])


def points_from_lists(points: Any, normals: Any, widths: Any, colors: Any,
                      where: str | None, fast: bool = False, prefix: str = "") -> PointData:
    """PointData from lists: ``points[i]`` = [x, y, z] and optional ``normals[i]``,
    ``widths[i]`` and ``colors[i]``; errors name ``prefix`` and the key and index."""
    p = numbers_array(points, f"{prefix}points", where, (3,), fast)
    if not len(p):
        raise BeamslError(f"'{prefix}points' holds no points", where)
    _check_size(len(p), "points", where or "")
    out = []
    for key, value, tail in (("normals", normals, (3,)), ("widths", widths, ()),
                             ("colors", colors, (3,))):
        if value is None:
            out.append(None)
            continue
        arr = numbers_array(value, f"{prefix}{key}", where, tail, fast)
        if len(arr) != len(p):
            raise BeamslError(f"'{prefix}{key}' must hold {len(p)} values (one a point), got "
                              f"{len(arr)}", where)
        out.append(arr)
    return PointData(p, out[0], out[1], out[2])


def _json_curves(data: bytes, name: str) -> CurveData:
    doc, fast = _json(data, name, _CURVE_KEYS, "curves", "points")
    return curves_from_lists(doc["curves"], doc.get("widths"), doc.get("colors"), name, fast)


def _json_points(data: bytes, name: str) -> PointData:
    doc, fast = _json(data, name, _POINT_KEYS, "points", "curves")
    return points_from_lists(doc["points"], doc.get("normals"), doc.get("widths"),
                             doc.get("colors"), name, fast)


# ------------------------------------------------------------------ CSV

def _csv_rows(data: bytes, name: str, curves: bool
              ) -> tuple[dict[str, int], list[tuple[int, list[str]]]]:
    reader = csv.reader(io.StringIO(_text(data), newline=""))
    header: list[str] | None = None
    rows: list[tuple[int, list[str]]] = []
    try:
        for row in reader:
            if not row or all(not c.strip() for c in row):
                continue
            if header is None:
                header = [c.strip().lower() for c in row]
                head_line = reader.line_num
                continue
            rows.append((reader.line_num, row))
    except csv.Error as err:
        raise BeamslError(f"invalid CSV: {err}", f"{name}:{reader.line_num}") from None
    if header is None:
        raise BeamslError("the CSV file is empty: it needs a header row (x,y,z,...)", name)
    where = f"{name}:{head_line}"
    cols: dict[str, int] = {}
    for i, c in enumerate(header):
        if c not in _CSV_COLUMNS:
            raise BeamslError(f"unknown column {shown_path(c)} (known: "
                              f"{', '.join(_CSV_COLUMNS)})", where)
        if c in cols:
            raise BeamslError(f"column '{c}' appears twice", where)
        cols[c] = i
    for need in ("x", "y", "z"):
        if need not in cols:
            raise BeamslError(f"the header has no column '{need}' (it needs x, y and z)",
                              where)
    for group in (("r", "g", "b"), ("nx", "ny", "nz")):
        have = [c for c in group if c in cols]
        if have and len(have) != 3:
            raise BeamslError(f"columns {', '.join(group)} come together; the header has "
                              f"only {', '.join(have)}", where)
    if curves and "nx" in cols:
        raise WrongContent("columns nx, ny, nz (normals) are for point files, not curves",
                           where, "points")
    if not curves and "curve" in cols:
        raise WrongContent("the file has a 'curve' column: it holds curves, not points",
                           where, "curves")
    if not rows:
        raise BeamslError("the CSV file holds a header but no rows", name)
    _check_size(len(rows), "rows", name)
    return cols, rows


def _csv_table(cols: dict[str, int], rows: list[tuple[int, list[str]]], name: str,
               skip: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    width = len(cols)
    check_allocation(80.0 * width * len(rows), f"{len(rows)} CSV rows", name)
    for lineno, row in rows:
        if len(row) != width:
            raise BeamslError(f"the row has {len(row)} values; the header has {width} "
                              "columns", f"{name}:{lineno}")
    table: dict[str, np.ndarray] = {}
    for c, i in cols.items():
        if c in skip:
            continue
        cells = [row[i] for _, row in rows]
        try:
            arr = np.array(cells, dtype=np.float64)
            bad = np.flatnonzero(~np.isfinite(arr))
            start = int(bad[0]) if bad.size else None
        except ValueError:  # some cell is no number: find it, for the message
            arr, start = np.zeros(0), 0
        if start is not None:
            for r in range(start, len(cells)):
                try:
                    x = float(cells[r])
                except ValueError:
                    raise BeamslError(f"column '{c}': {shown_path(cells[r].strip())} is not "
                                      "a number", f"{name}:{rows[r][0]}") from None
                if not math.isfinite(x):
                    raise BeamslError(f"column '{c}': {shown_path(cells[r].strip())} is not "
                                      "finite", f"{name}:{rows[r][0]}")
            if len(arr) != len(cells):  # every cell parses one by one after all
                arr = np.array([float(x) for x in cells])
        table[c] = arr
    return table


def _csv_curves(data: bytes, name: str) -> CurveData:
    cols, rows = _csv_rows(data, name, curves=True)
    table = _csv_table(cols, rows, name, skip=("curve",))
    counts: list[int] = []
    if "curve" in cols:
        seen: set[int] = set()
        last: int | None = None
        for lineno, row in rows:
            cell = row[cols["curve"]].strip()
            try:
                cid = int(cell)
            except ValueError:
                raise BeamslError(f"column 'curve': {shown_path(cell)} is not a whole number "
                                  "(a curve id)", f"{name}:{lineno}") from None
            if cid != last:
                if cid in seen:
                    raise BeamslError(f"column 'curve': curve {cid} appears again after "
                                      "other curves; the rows of one curve must be "
                                      "consecutive", f"{name}:{lineno}")
                seen.add(cid)
                counts.append(0)
                last = cid
            counts[-1] += 1
    else:
        counts = [len(rows)]
    xyz = np.stack([table["x"], table["y"], table["z"]], axis=1)
    width = table.get("width")
    color = np.stack([table["r"], table["g"], table["b"]], axis=1) if "r" in table else None
    return CurveData(xyz, _offsets(counts), width, color)


def _csv_points(data: bytes, name: str) -> PointData:
    cols, rows = _csv_rows(data, name, curves=False)
    table = _csv_table(cols, rows, name)
    xyz = np.stack([table["x"], table["y"], table["z"]], axis=1)
    normals = (np.stack([table["nx"], table["ny"], table["nz"]], axis=1)
               if "nx" in table else None)
    color = np.stack([table["r"], table["g"], table["b"]], axis=1) if "r" in table else None
    return PointData(xyz, normals, table.get("width"), color)


# ------------------------------------------------------------------ USD

def _pxr() -> Any:
    try:
        from pxr import Sdf, Tf, Usd, UsdGeom
    except ImportError:
        raise BeamslError("reading USD files needs usd-core (pip install usd-core)") from None
    return Sdf, Tf, Usd, UsdGeom


def _tf_text(err: BaseException) -> str:
    """The message of a pxr error without its C++ source location."""
    text = str(err).strip()
    for line in text.splitlines():
        if " : " in line:
            text = line.split(" : ", 1)[1].strip().strip("'")
            break
    text = re.sub(r"pxrInternal_\w+?__pxrReserved__::", "", text)
    return shown_path(text or type(err).__name__)[1:-1]


def _confined_layers(full: Path, access: FileAccess, name: str) -> list[Any]:
    """Open ``full`` and every layer it names (sublayers, references, payloads), each
    checked against ``access`` before it is opened, anchored as USD anchors them; refuse
    value clips.  Returns the open layers, to keep them alive while the stage opens."""
    Sdf, _, _, _ = _pxr()
    layers: list[Any] = []
    budget = MAX_CURVE_FILE_BYTES
    seen: set[str] = set()
    todo = [str(full)]
    while todo:
        ident = todo.pop()
        if ident in seen:
            continue
        seen.add(ident)
        budget -= check_file(ident, budget, "USD layer").st_size
        layer = Sdf.Layer.FindOrOpen(ident)
        if layer is None:
            raise BeamslError(f"cannot open USD layer {shown_path(ident)}", name)
        layers.append(layer)
        clips: list[str] = []

        def visit(path: Any) -> None:
            if path.IsPrimPath():
                spec = layer.GetPrimAtPath(path)
                if spec and (spec.HasInfo("clips") or spec.HasInfo("clipSets")):
                    clips.append(str(path))
        layer.Traverse(Sdf.Path.absoluteRootPath, visit)
        if clips:
            raise BeamslError(f"prim {clips[0]} uses value clips, which confined mode does "
                              "not read", name)
        folder = os.path.dirname(ident)
        for dep in layer.GetCompositionAssetDependencies():
            access.resolve(dep, Path(folder), "USD layer named by the file", name)
            anchored = os.path.normpath(os.path.join(folder, dep))
            try:
                check_file(anchored, budget, "USD layer")
            except BeamslError as err:
                raise BeamslError(f"USD layer {shown_path(dep)}: {err.message}", name
                                  ) from None
            todo.append(anchored)
    return layers


def _open_stage(full: Path, name: str, access: FileAccess) -> Any:
    Sdf, Tf, Usd, _ = _pxr()
    try:
        check_file(full, MAX_CURVE_FILE_BYTES, "USD file")
    except BeamslError as err:
        raise BeamslError(err.message, name) from None
    try:
        keep = _confined_layers(full, access, name) if access.confined else []
        stage = Usd.Stage.Open(str(full), Usd.Stage.LoadAll)
        del keep
    except BeamslError:
        raise
    except Exception as err:  # pxr raises Tf.ErrorException (and Boost.Python errors)
        raise BeamslError(f"cannot read USD file: {_tf_text(err)}", name) from None
    if stage is None:
        raise BeamslError("cannot read USD file", name)
    if access.confined:
        for layer in stage.GetUsedLayers():
            real = layer.realPath
            if real and access.allowed(real) is None:
                raise BeamslError(f"USD layer {shown_path(layer.identifier)}: outside the "
                                  "folders that confined mode allows", name)
    return stage


def _prim_time(attr: Any, time_code: float | None) -> Any:
    """The time to read a prim at: ``time_code``, else Default, else the earliest sample
    of ``attr`` (its points) when it has no default value."""
    _, _, Usd, _ = _pxr()
    if time_code is not None:
        return Usd.TimeCode(time_code)
    if attr.Get(Usd.TimeCode.Default()) is None:
        samples = attr.GetTimeSamples()
        if samples:
            return Usd.TimeCode(samples[0])
    return Usd.TimeCode.Default()


def _value(attr: Any, time: Any) -> Any:
    """``attr`` at ``time``; at Default, its earliest sample where it has no default."""
    if not attr or not attr.HasValue():
        return None
    value = attr.Get(time)
    if value is None and time.IsDefault():
        samples = attr.GetTimeSamples()
        if samples:
            value = attr.Get(samples[0])
    return value


def _primvar(prim: Any, pv_name: str, time: Any) -> tuple[np.ndarray | None, str]:
    """A primvar's flattened (indices applied) values at ``time`` and its interpolation."""
    _, _, Usd, UsdGeom = _pxr()
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar(pv_name)
    if not pv or not pv.HasValue():
        return None, ""
    t = time
    if time.IsDefault() and pv.GetAttr().Get(time) is None:
        samples = pv.GetAttr().GetTimeSamples()
        if samples:
            t = Usd.TimeCode(samples[0])
    value = pv.ComputeFlattened(t)
    if value is None or len(value) == 0:
        return None, ""
    return np.asarray(value, dtype=np.float64), str(pv.GetInterpolation())


def _array(value: Any, tail: tuple[int, ...], label: str, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    arr = arr.reshape((-1,) + tail)
    bad = _first_bad(arr)
    if bad is not None:
        raise BeamslError(f"'{label}[{bad}]' is not finite ({arr[bad].tolist()})", where)
    return arr


def _world(prim: Any, time: Any, where: str) -> np.ndarray:
    """The prim's local-to-world transform; read at Default, USD ignores time samples, so
    an animated transform is then taken at its earliest sample."""
    _, _, Usd, UsdGeom = _pxr()
    at = Usd.TimeCode.EarliestTime() if time.IsDefault() else time
    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(at), dtype=np.float64)
    if not np.isfinite(m).all():
        raise BeamslError("the prim's transform is not finite", where)
    return m


def _bezier(t: np.ndarray) -> np.ndarray:
    s = 1.0 - t
    return np.stack([s ** 3, 3 * t * s * s, 3 * t * t * s, t ** 3], axis=1)


def _bspline(t: np.ndarray) -> np.ndarray:
    t2, t3 = t * t, t * t * t
    return np.stack([(1 - t) ** 3, 3 * t3 - 6 * t2 + 4, -3 * t3 + 3 * t2 + 3 * t + 1, t3],
                    axis=1) / 6.0


def _catmull_rom(t: np.ndarray) -> np.ndarray:
    t2, t3 = t * t, t * t * t
    return 0.5 * np.stack([-t3 + 2 * t2 - t, 3 * t3 - 5 * t2 + 2, -3 * t3 + 4 * t2 + t,
                           t3 - t2], axis=1)


_BASES = {"bezier": _bezier, "bspline": _bspline, "catmullRom": _catmull_rom}


@dataclass
class _Plan:
    """How one curve's polyline comes from its control values: polyline vertex i is
    ``sum_j w[i, j] * ext[idx[i, j]]`` with ``ext`` the control values (with a phantom
    one at each end when ``pinned``), and ``sum_j vw[i, j] * varying[vidx[i, j]]`` for
    the curve's ``n_varying`` varying values."""

    idx: np.ndarray
    w: np.ndarray
    vidx: np.ndarray
    vw: np.ndarray
    n_varying: int
    pinned: bool

    def vertex(self, values: np.ndarray) -> np.ndarray:
        if self.pinned:  # phantom points 2 P0 - P1 and 2 Pn-1 - Pn-2 (the USD rule)
            values = np.concatenate([2 * values[:1] - values[1:2], values,
                                     2 * values[-1:] - values[-2:-1]])
        return np.einsum("ij,ij...->i...", self.w, values[self.idx])

    def varying(self, values: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij...->i...", self.vw, values[self.vidx])


def _plan(n: int, kind: str, basis: str, wrap: str, k: int, where: str) -> _Plan:
    """The plan of curve ``k`` with ``n`` control vertices (USD's segment rules)."""
    periodic = wrap == "periodic"
    if kind == "linear":
        if n < 2:
            raise BeamslError(f"curve {k} has {n} vertices; a linear curve needs at least 2",
                              where)
        order = np.arange(n + periodic) % n
        one = np.zeros((len(order), 4))
        one[:, 0] = 1.0
        two = np.zeros((len(order), 2))
        two[:, 0] = 1.0
        return _Plan(np.repeat(order[:, None], 4, axis=1), one,
                     np.repeat(order[:, None], 2, axis=1), two, n, False)
    if basis not in _BASES:
        raise BeamslError(f"unknown curve basis {shown_path(basis)} (USD has bezier, "
                          "bspline, catmullRom)", where)
    pinned = wrap == "pinned" and basis != "bezier"
    if basis == "bezier":
        step = 3
        ok = (n >= 3 and n % 3 == 0) if periodic else (n >= 4 and (n - 4) % 3 == 0)
        segments = n // 3 if periodic else (n - 4) // 3 + 1
        rule = "a multiple of 3" if periodic else "4, 7, 10, ... (3 k + 1)"
    else:
        step = 1
        ok = n >= (3 if periodic else 2 if pinned else 4)
        segments = n if periodic else n - 1 if pinned else n - 3
        rule = f"at least {3 if periodic else 2 if pinned else 4}"
    if not ok:
        raise BeamslError(f"curve {k} has {n} vertices; a {wrap} cubic {basis} curve needs "
                          f"{rule}", where)
    m = n + 2 if pinned else n
    t = np.arange(CUBIC_SAMPLES) / CUBIC_SAMPLES
    seg = np.repeat(np.arange(segments), CUBIC_SAMPLES)
    tt = np.tile(t, segments)
    seg = np.append(seg, segments - 1)  # the last segment's end closes the polyline
    tt = np.append(tt, 1.0)
    idx = (seg[:, None] * step + np.arange(4)[None, :]) % m
    n_varying = segments if periodic else segments + 1
    vidx = np.stack([seg, seg + 1], axis=1) % n_varying
    vw = np.stack([1.0 - tt, tt], axis=1)
    return _Plan(idx, _BASES[basis](tt), vidx, vw, n_varying, pinned)


def _expand(values: np.ndarray | None, interp: str, plans: list[_Plan], counts: np.ndarray,
            label: str, where: str) -> np.ndarray | None:
    """A primvar on the curves' polyline vertices by its interpolation."""
    if values is None:
        return None
    n_curves, n_points = len(counts), int(counts.sum())
    n_varying = sum(p.n_varying for p in plans)
    want = {"constant": 1, "uniform": n_curves, "vertex": n_points, "varying": n_varying,
            "faceVarying": n_varying}
    if interp not in want:
        raise BeamslError(f"'{label}' has interpolation {shown_path(interp)}, which curves "
                          "do not take", where)
    if len(values) != want[interp] and not (interp == "constant" and len(values) >= 1):
        raise BeamslError(f"'{label}' ({interp}) must hold {want[interp]} values, got "
                          f"{len(values)}", where)
    out = []
    v0 = vy0 = 0
    for k, (plan, n) in enumerate(zip(plans, counts)):
        rows = len(plan.idx)
        if interp == "constant":
            out.append(np.repeat(values[:1], rows, axis=0))
        elif interp == "uniform":
            out.append(np.repeat(values[k:k + 1], rows, axis=0))
        elif interp == "vertex":
            out.append(plan.vertex(values[v0:v0 + n]))
        else:
            out.append(plan.varying(values[vy0:vy0 + plan.n_varying]))
        v0 += n
        vy0 += plan.n_varying
    return np.concatenate(out)


def _point_values(values: np.ndarray | None, interp: str, n: int, label: str,
                  where: str) -> np.ndarray | None:
    """A primvar on the points of a Points prim."""
    if values is None:
        return None
    if interp in ("constant", "uniform") and len(values) >= 1:
        return np.repeat(values[:1], n, axis=0)
    if len(values) != n:
        raise BeamslError(f"'{label}' ({interp or 'vertex'}) must hold {n} values (one a "
                          f"point), got {len(values)}", where)
    return values


def _scale(m: np.ndarray) -> float:
    """How the transform scales lengths: widths move with it (the cube root of |det|)."""
    return abs(float(np.linalg.det(m[:3, :3]))) ** (1.0 / 3.0)


def _usd_curve_prim(prim: Any, time_code: float | None, where: str
                    ) -> tuple[np.ndarray, list[int], np.ndarray | None, np.ndarray | None]:
    _, _, _, UsdGeom = _pxr()
    curves = UsdGeom.BasisCurves(prim)
    pattr = curves.GetPointsAttr()
    time = _prim_time(pattr, time_code)
    raw = _value(pattr, time)
    points = _array(raw if raw is not None else [], (3,), "points", where)
    counts = np.asarray(_value(curves.GetCurveVertexCountsAttr(), time) or [], dtype=np.int64)
    if (counts < 0).any():
        raise BeamslError("'curveVertexCounts' holds a negative count", where)
    if int(counts.sum()) != len(points):
        raise BeamslError(f"'curveVertexCounts' adds up to {int(counts.sum())}; the prim has "
                          f"{len(points)} points", where)
    kind = str(_value(curves.GetTypeAttr(), time) or "cubic")
    basis = str(_value(curves.GetBasisAttr(), time) or "bezier")
    wrap = str(_value(curves.GetWrapAttr(), time) or "nonperiodic")
    if kind not in ("linear", "cubic"):
        raise BeamslError(f"unknown curve type {shown_path(kind)} (USD has linear, cubic)",
                          where)
    if wrap not in ("nonperiodic", "periodic", "pinned"):
        raise BeamslError(f"unknown curve wrap {shown_path(wrap)} (USD has nonperiodic, "
                          "periodic, pinned)", where)
    plans = [_plan(int(n), kind, basis, wrap, k, where) for k, n in enumerate(counts)]
    m = _world(prim, time, where)
    rows = [len(p.idx) for p in plans]
    check_allocation(80.0 * sum(rows), f"{sum(rows)} curve vertices", where)
    pos = _expand(points, "vertex", plans, counts, "points", where)
    assert pos is not None
    pos = pos @ m[:3, :3] + m[3, :3]
    bad = _first_bad(pos)
    if bad is not None:
        raise BeamslError("the curves are not finite in world space", where)
    wattr = curves.GetWidthsAttr()
    wraw = _value(wattr, time)
    width = None
    if wraw is not None and len(wraw):
        width = _expand(_array(wraw, (), "widths", where), str(curves.GetWidthsInterpolation()),
                        plans, counts, "widths", where)
        assert width is not None
        width = np.maximum(width, 0.0) * _scale(m)  # cubic bases can overshoot below 0
    col, interp = _primvar(prim, "displayColor", time)
    color = None
    if col is not None:
        color = _expand(_array(col, (3,), "primvars:displayColor", where), interp, plans,
                        counts, "primvars:displayColor", where)
    return pos, rows, width, color


def _usd_point_prim(prim: Any, time_code: float | None, where: str
                    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None,
                               np.ndarray | None]:
    _, _, _, UsdGeom = _pxr()
    pts = UsdGeom.Points(prim)
    pattr = pts.GetPointsAttr()
    time = _prim_time(pattr, time_code)
    raw = _value(pattr, time)
    points = _array(raw if raw is not None else [], (3,), "points", where)
    n = len(points)
    m = _world(prim, time, where)
    pos = points @ m[:3, :3] + m[3, :3]
    if _first_bad(pos) is not None:
        raise BeamslError("the points are not finite in world space", where)
    wraw = _value(pts.GetWidthsAttr(), time)
    width = None
    if wraw is not None and len(wraw):
        width = _point_values(_array(wraw, (), "widths", where),
                              str(pts.GetWidthsInterpolation()), n, "widths", where)
        width = None if width is None else width * _scale(m)
    nraw = _value(pts.GetNormalsAttr(), time)
    normals = None
    if nraw is not None and len(nraw):
        normals = _point_values(_array(nraw, (3,), "normals", where),
                                str(pts.GetNormalsInterpolation()), n, "normals", where)
        a = m[:3, :3]
        if np.linalg.det(a) == 0.0:
            raise BeamslError("the prim's transform is singular: its normals are undefined",
                              where)
        normals = normals @ np.linalg.inv(a).T  # row vectors: n' = n A^-T
    col, interp = _primvar(prim, "displayColor", time)
    color = None
    if col is not None:
        color = _point_values(_array(col, (3,), "primvars:displayColor", where), interp, n,
                              "primvars:displayColor", where)
    return pos, normals, width, color


def _usd_prims(full: Path, name: str, access: FileAccess, type_name: str
               ) -> tuple[Any, list[Any], dict[str, int]]:
    """The stage, its visible prims of ``type_name`` and a count of its geometry types."""
    _, _, Usd, UsdGeom = _pxr()
    stage = _open_stage(full, name, access)
    found: list[Any] = []
    kinds: dict[str, int] = {}
    try:
        for prim in stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
            t = str(prim.GetTypeName())
            if prim.IsA(UsdGeom.Gprim):
                kinds[t] = kinds.get(t, 0) + 1
            if t == type_name:
                if UsdGeom.Imageable(prim).ComputeVisibility() != UsdGeom.Tokens.invisible:
                    found.append(prim)
    except Exception as err:
        raise BeamslError(f"cannot read USD file: {_tf_text(err)}", name) from None
    if not found:
        held = ", ".join(f"{v} {k}" for k, v in sorted(kinds.items())) or "no geometry"
        message = f"the USD file holds no visible {type_name} prims (it holds {held})"
        other = next((kind for t, kind in (("Points", "points"), ("BasisCurves", "curves"),
                                           ("Mesh", "mesh")) if t in kinds), None)
        if other is not None:
            raise WrongContent(message, name, other)
        raise BeamslError(message, name)
    return stage, found, kinds


def _usd_guard(name: str, prim: Any) -> str:
    return f"{name}:{prim.GetPath()}"


def _usd_read(full: Path, name: str, access: FileAccess, type_name: str,
              read_prim: Any, what: str, time_code: float | None) -> list[Any]:
    """``read_prim(prim, time_code, where)`` of every ``type_name`` prim; pxr's errors
    become BeamslErrors naming the file and the prim."""
    stage, prims, _ = _usd_prims(full, name, access, type_name)
    parts = []
    for prim in prims:
        where = _usd_guard(name, prim)
        try:
            parts.append(read_prim(prim, time_code, where))
        except BeamslError:
            raise
        except Exception as err:
            raise BeamslError(f"cannot read the {what}: {_tf_text(err)}", where) from None
    del stage
    return parts


def _usd_curves(full: Path, name: str, access: FileAccess, time_code: float | None
                ) -> CurveData:
    parts = _usd_read(full, name, access, "BasisCurves", _usd_curve_prim, "curves", time_code)
    rows = [r for p in parts for r in p[1]]
    if not rows:
        raise BeamslError("the USD file's BasisCurves prims hold no curves", name)
    verts = np.concatenate([p[0] for p in parts])
    _check_size(len(verts), "curve vertices", name)
    width = color = None
    if any(p[2] is not None for p in parts):  # 0 on prims without widths
        width = np.concatenate([p[2] if p[2] is not None else np.zeros(len(p[0]))
                                for p in parts])
    if any(p[3] is not None for p in parts):  # 1 on prims without a colour
        color = np.concatenate([p[3] if p[3] is not None else np.ones((len(p[0]), 3))
                                for p in parts])
    return CurveData(verts, _offsets(rows), width, color)


def _usd_points(full: Path, name: str, access: FileAccess, time_code: float | None
                ) -> PointData:
    parts = _usd_read(full, name, access, "Points", _usd_point_prim, "points", time_code)
    pts = np.concatenate([p[0] for p in parts])
    if not len(pts):
        raise BeamslError("the USD file's Points prims hold no points", name)
    _check_size(len(pts), "points", name)
    fill = (None, np.array([0.0, 0.0, 1.0]), 0.0, 1.0)
    out: list[np.ndarray | None] = [pts]
    for j in (1, 2, 3):
        if any(p[j] is not None for p in parts):
            out.append(np.concatenate([
                p[j] if p[j] is not None else
                np.broadcast_to(fill[j], (len(p[0]),) + ((3,) if j != 2 else ())).copy()
                for p in parts]))
        else:
            out.append(None)
    return PointData(pts, out[1], out[2], out[3])


# ------------------------------------------------------------------ entry points

def load_curves(path: str | os.PathLike[str], access: FileAccess = UNCONFINED,
                where: str | None = None, time_code: float | None = None) -> CurveData:
    """The polylines of a curve file (CURVE_FORMATS), world space for USD at
    ``time_code`` (None: the default value, or the earliest sample where there is none).
    Errors name the file as ``where`` (default: the path as given)."""
    full, name, fmt = _source(path, access, where, "curve file")
    t = _time(time_code, name)
    if fmt in USD_FORMATS:
        return _usd_curves(full, name, access, t)
    data = _read(full, name, "curve file")
    return {"obj": _obj_curves, "json": _json_curves, "csv": _csv_curves}[fmt](data, name)


def load_points(path: str | os.PathLike[str], access: FileAccess = UNCONFINED,
                where: str | None = None, time_code: float | None = None) -> PointData:
    """The points of a point file (CURVE_FORMATS: OBJ ``p`` records or bare vertices, USD
    Points prims, JSON, CSV), with their normals, widths and colours where given."""
    full, name, fmt = _source(path, access, where, "point file")
    t = _time(time_code, name)
    if fmt in USD_FORMATS:
        return _usd_points(full, name, access, t)
    data = _read(full, name, "point file")
    return {"obj": _obj_points, "json": _json_points, "csv": _csv_points}[fmt](data, name)


__all__ = ["CurveData", "PointData", "WrongContent", "load_curves", "load_points",
           "curves_from_lists", "points_from_lists", "numbers_array", "CURVE_FORMATS",
           "MAX_CURVE_FILE_BYTES", "CUBIC_SAMPLES"]
