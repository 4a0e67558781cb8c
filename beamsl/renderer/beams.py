"""Photon beams as structure-of-arrays: straight beams, curved (polyline) beams, the
device-ready segment list the renderers consume, and the ``.npz`` beam file
(docs/beam-file.md)."""
from __future__ import annotations

import os
import re
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..base.atomic import atomic_output
from ..base.diagnostics import BeamslError
from ..base.inputs import MAX_BEAM_FILE_BYTES, check_npz, open_limited

FORMAT = "beamsl-beams-1"
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_INT32 = np.iinfo(np.int32)
# The device renders in float32: beam data outside its normal range becomes inf or 0 there.
_F32_MAX = float(np.finfo(np.float32).max)
_F32_TINY = float(np.finfo(np.float32).tiny)


def _floats(value: Any, key: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise BeamslError(f"'{key}' must hold numbers") from None
    return arr


def _shaped(value: Any, key: str, n: int, width: int | None, grey: bool = False,
            scalar: bool = False) -> np.ndarray:
    """``value`` as (n,) or (n, width) float64; ``scalar`` and ``grey`` allow shorthands."""
    arr = _floats(value, key)
    if scalar and arr.ndim == 0:
        arr = np.full((n,) if width is None else (n, width), float(arr))
    elif grey and width is not None and arr.shape == (n,):
        arr = np.repeat(arr[:, None], width, axis=1)
    want = (n,) if width is None else (n, width)
    if arr.shape != want:
        shape = "(N,)" if width is None else f"(N, {width})"
        raise BeamslError(f"'{key}' must have shape {shape} with N = {n}, got {arr.shape}")
    return arr


def _first_bad(bad: np.ndarray) -> int:
    return int(np.flatnonzero(bad.reshape(len(bad), -1).any(axis=1))[0])


def _check_finite(arr: np.ndarray, key: str, what: str) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        i = _first_bad(bad)
        value = arr[i][~np.isfinite(arr[i])].ravel()[0] if arr.ndim > 1 else arr[i]
        raise BeamslError(f"{what} {i}: '{key}' is not finite ({value})")


def _check_float32(arr: np.ndarray, key: str, what: str) -> None:
    bad = np.abs(arr) > _F32_MAX
    if bad.any():
        i = _first_bad(bad)
        value = np.ravel(arr[i])[np.ravel(bad[i])][0]
        raise BeamslError(f"{what} {i}: '{key}' is outside the float32 range of the renderer "
                          f"({value}; |x| must be <= {_F32_MAX:.7g})")


def _check_radius_float32(arr: np.ndarray, key: str, what: str) -> None:
    bad = arr < _F32_TINY
    if bad.any():
        i = _first_bad(bad)
        raise BeamslError(f"{what} {i}: '{key}' is below the float32 normal range of the "
                          f"renderer ({arr[i]}; it must be >= {_F32_TINY:.7g})")


def _unit_rows(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` scaled to unit length; pre-scaling by the largest component keeps
    directions like (1e200, 1e200, 0) or (1e-200, 0, 0) from overflowing or underflowing."""
    scale = np.max(np.abs(v), axis=1, keepdims=True) if v.size else np.ones((len(v), 1))
    v = v / np.where(scale > 0.0, scale, 1.0)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _check_min(arr: np.ndarray, key: str, what: str, strict: bool) -> None:
    bad = arr <= 0.0 if strict else arr < 0.0
    if bad.any():
        i = _first_bad(bad)
        value = arr[i].min() if arr.ndim > 1 else arr[i]
        need = "> 0" if strict else ">= 0"
        raise BeamslError(f"{what} {i}: '{key}' must be {need} ({value})")


def _ids(value: Any, key: str, n: int, what: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != (n,):
        raise BeamslError(f"'{key}' must have shape (N,) with N = {n}, got {arr.shape}")
    if n == 0:
        return np.zeros(0, np.int32)
    if arr.dtype.kind not in "iuf" and arr.dtype != np.bool_:
        raise BeamslError(f"'{key}' must hold whole numbers, got {arr.dtype}")
    as_float = arr.astype(np.float64)
    bad = ~np.isfinite(as_float) | (as_float != np.round(as_float)) | (as_float < _INT32.min) | (
        as_float > _INT32.max)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BeamslError(f"{what} {i}: '{key}' must be a whole number in the int32 range "
                          f"({arr[i]})")
    return as_float.astype(np.int32)


def _attributes(attrs: dict[str, Any] | None, prefix: str, n: int, what: str) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name, value in (attrs or {}).items():
        if not isinstance(name, str) or not _NAME.match(name):
            raise BeamslError(f"attribute name {name!r} is not an identifier")
        arr = _floats(value, prefix + name)
        if arr.shape != (n, 3):  # (N, 3): a colour or vector attribute
            arr = _shaped(value, prefix + name, n, None, scalar=True)
        _check_finite(arr, prefix + name, what)
        out[name] = arr
    return out


@dataclass(eq=False)
class CurvedBeams:
    """Polyline beams in CSR form: curve ``k`` has vertices ``offsets[k]:offsets[k+1]``.

    ``radius`` is per vertex (M,) or one number; ``power`` per vertex (M, 3), (M,) grey or
    one number; ``beam_id`` (Nc,) (filled in by ``Beams`` when None); ``attributes`` are
    per curve (Nc,).
    """

    vertices: Any
    offsets: Any
    radius: Any
    power: Any = 1.0
    beam_id: Any = None
    attributes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.vertices = _floats(self.vertices, "curve_vertices")
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise BeamslError(f"'curve_vertices' must have shape (M, 3), got {self.vertices.shape}")
        m = len(self.vertices)
        offsets = np.asarray(self.offsets)
        if offsets.ndim != 1 or len(offsets) < 1 or offsets.dtype.kind not in "iuf":
            raise BeamslError(f"'curve_offsets' must be a list of Nc + 1 whole numbers, "
                              f"got shape {offsets.shape}")
        as_float = offsets.astype(np.float64)
        if not np.all(np.isfinite(as_float)) or np.any(as_float != np.round(as_float)):
            raise BeamslError("'curve_offsets' must hold whole numbers")
        self.offsets = as_float.astype(np.int64)
        if self.offsets[0] != 0 or self.offsets[-1] != m:
            raise BeamslError(f"'curve_offsets' must start at 0 and end at the vertex count {m}, "
                              f"got {int(self.offsets[0])} .. {int(self.offsets[-1])}")
        counts = np.diff(self.offsets)
        if np.any(counts < 2):
            k = int(np.flatnonzero(counts < 2)[0])
            raise BeamslError(f"curve {k}: has {int(counts[k])} vertices; a curve needs at least 2")
        self.radius = _shaped(self.radius, "curve_radius", m, None, scalar=True)
        self.power = _shaped(self.power, "curve_power", m, 3, grey=True, scalar=True)
        nc = len(counts)
        if self.beam_id is not None:
            self.beam_id = _ids(self.beam_id, "curve_beam_id", nc, "curve")
        self.attributes = _attributes(self.attributes, "curve_attr_", nc, "curve")
        self.validate()

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def curve_of_vertex(self) -> np.ndarray:
        """(M,) index of the curve each vertex belongs to."""
        return np.repeat(np.arange(len(self)), np.diff(self.offsets))

    def validate(self) -> None:
        """Raise BeamslError naming the curve (and vertex) of the first bad value."""
        cid = self.curve_of_vertex()
        for arr, key in ((self.vertices, "curve_vertices"), (self.radius, "curve_radius"),
                         (self.power, "curve_power")):
            bad = ~np.isfinite(arr)
            if bad.any():
                j = _first_bad(bad)
                raise BeamslError(f"curve {cid[j]} vertex {j}: '{key}' is not finite "
                                  f"({np.ravel(arr[j])[~np.isfinite(np.ravel(arr[j]))][0]})")
        for arr, key, strict in ((self.radius, "curve_radius", True),
                                 (self.power, "curve_power", False)):
            bad = arr <= 0.0 if strict else arr < 0.0
            if bad.any():
                j = _first_bad(bad)
                need = "> 0" if strict else ">= 0"
                raise BeamslError(f"curve {cid[j]} vertex {j}: '{key}' must be {need} "
                                  f"({np.min(arr[j])})")
        for arr, key in ((self.vertices, "curve_vertices"), (self.radius, "curve_radius"),
                         (self.power, "curve_power")):
            bad = np.abs(arr) > _F32_MAX
            if key == "curve_radius":
                bad = bad | (arr < _F32_TINY)
            if bad.any():
                j = _first_bad(bad)
                raise BeamslError(f"curve {cid[j]} vertex {j}: '{key}' is outside the float32 "
                                  f"range of the renderer ({np.ravel(arr[j])[np.ravel(bad[j])][0]})")
        for name, arr in self.attributes.items():
            _check_float32(arr, "curve_attr_" + name, "curve")

    def path_length(self) -> np.ndarray:
        """(Nc,) arc length of each curve."""
        seg = np.linalg.norm(np.diff(self.vertices, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        return cum[self.offsets[1:] - 1] - cum[self.offsets[:-1]]

    def subset(self, indices: np.ndarray) -> "CurvedBeams":
        """The curves ``indices`` (in that order)."""
        counts = np.diff(self.offsets)[indices]
        new_off = np.concatenate([[0], np.cumsum(counts)])
        local = np.arange(new_off[-1]) - np.repeat(new_off[:-1], counts)
        vidx = np.repeat(self.offsets[:-1][indices], counts) + local
        return CurvedBeams(self.vertices[vidx], new_off, self.radius[vidx], self.power[vidx],
                           None if self.beam_id is None else self.beam_id[indices],
                           {k: v[indices] for k, v in self.attributes.items()})


@dataclass(eq=False)
class Segments:
    """Every straight beam and every polyline segment as device-ready arrays (float32 unless
    ``Beams.segments`` was asked for another float type; ids int32).

    Positions are relative to ``camera_position`` (subtracted in float64). ``v0`` is the
    arc length before the segment (0 for straight beams), ``total_length`` the beam's whole
    length, ``beam_start`` the start of the segment's beam, ``parent`` the beam's index in
    ``Beams`` (straight beams first, then curves).
    """

    start: np.ndarray
    direction: np.ndarray
    length: np.ndarray
    radius: np.ndarray
    power: np.ndarray
    beam_id: np.ndarray
    v0: np.ndarray
    total_length: np.ndarray
    beam_start: np.ndarray
    parent: np.ndarray
    attributes: dict[str, np.ndarray]
    camera_position: np.ndarray

    def __len__(self) -> int:
        return len(self.length)


@dataclass(eq=False)
class Beams:
    """Straight beams (N of them) and optional curved beams, validated on construction.

    ``radius`` may be one number, ``power`` (N,) grey; ``direction`` is normalised;
    ``beam_id`` defaults to ``arange(N)`` (curves without ids continue from N).
    ``attributes`` are per-beam float arrays by name, (N,) or (N, 3) for colour and vector
    attributes; straight and curved beams, when both
    are present, must carry the same attribute names.
    """

    start: Any = None
    direction: Any = None
    length: Any = None
    radius: Any = None
    power: Any = None
    beam_id: Any = None
    attributes: dict[str, Any] = field(default_factory=dict)
    curves: CurvedBeams | None = None

    def __post_init__(self) -> None:
        if self.start is None:
            given = [k for k in ("direction", "length", "power", "beam_id")
                     if getattr(self, k) is not None]
            if given:
                raise BeamslError(f"'{given[0]}' is given without 'start'")
            self.start = np.zeros((0, 3))
            n = 0
        else:
            self.start = _floats(self.start, "start")
            if self.start.ndim != 2 or self.start.shape[1] != 3:
                raise BeamslError(f"'start' must have shape (N, 3), got {self.start.shape}")
            n = len(self.start)
        for key in ("direction", "length", "radius", "power"):
            if getattr(self, key) is None:
                if n:
                    raise BeamslError(f"'{key}' is missing")
                setattr(self, key, np.zeros((0, 3) if key in ("direction", "power") else 0))
        self.direction = _shaped(self.direction, "direction", n, 3)
        self.length = _shaped(self.length, "length", n, None, scalar=True)
        self.radius = _shaped(self.radius, "radius", n, None, scalar=True)
        self.power = _shaped(self.power, "power", n, 3, grey=True, scalar=True)
        self.beam_id = (np.arange(n, dtype=np.int32) if self.beam_id is None
                        else _ids(self.beam_id, "beam_id", n, "beam"))
        self.attributes = _attributes(self.attributes, "attr_", n, "beam")
        if self.curves is not None and not isinstance(self.curves, CurvedBeams):
            raise BeamslError("'curves' must be a CurvedBeams")
        if self.curves is not None and self.curves.beam_id is None:
            self.curves = replace(self.curves, beam_id=n + np.arange(len(self.curves)))
        self.validate()
        self.direction = _unit_rows(self.direction)

    @property
    def n_straight(self) -> int:
        """Number of straight beams."""
        return len(self.start)

    def __len__(self) -> int:
        return self.n_straight + (len(self.curves) if self.curves is not None else 0)

    def attribute_names(self) -> list[str]:
        """Attribute names (sorted) of the beams present."""
        if self.n_straight == 0 and self.curves is not None:
            return sorted(self.curves.attributes)
        return sorted(self.attributes)

    def validate(self, where: str | None = None) -> None:
        """Raise BeamslError (with ``where``) naming the field and beam of the first bad value."""
        try:
            for key in ("start", "direction", "length", "radius", "power"):
                _check_finite(getattr(self, key), key, "beam")
            zero = ~(np.max(np.abs(self.direction), axis=1, initial=0.0) > 0.0)
            if zero.any():
                raise BeamslError(f"beam {int(np.flatnonzero(zero)[0])}: 'direction' has zero length")
            _check_min(self.length, "length", "beam", strict=False)
            _check_min(self.radius, "radius", "beam", strict=True)
            _check_min(self.power, "power", "beam", strict=False)
            for key in ("start", "length", "radius", "power"):
                _check_float32(getattr(self, key), key, "beam")
            _check_radius_float32(self.radius, "radius", "beam")
            for name, arr in self.attributes.items():
                _check_finite(arr, "attr_" + name, "beam")
                _check_float32(arr, "attr_" + name, "beam")
            if self.curves is not None:
                self.curves.validate()
                if self.n_straight and len(self.curves):
                    straight, curved = set(self.attributes), set(self.curves.attributes)
                    if straight != curved:
                        name = sorted(straight ^ curved)[0]
                        has, lacks = (("straight", "curved") if name in straight
                                      else ("curved", "straight"))
                        raise BeamslError(f"attribute '{name}' is given for the {has} beams "
                                          f"but not for the {lacks} ones")
        except BeamslError as err:
            if where is None:
                raise
            raise BeamslError(err.message, where) from None

    def segments(self, camera_position: Any, dtype: Any = np.float32) -> Segments:
        """All beams as one segment list relative to ``camera_position`` (subtracted in
        float64), with float arrays of ``dtype``: float32 for the device, float64 for the
        reference renderer."""
        cam = np.asarray(camera_position, dtype=np.float64).reshape(3)
        n = self.n_straight
        f32 = np.dtype(dtype)
        if f32.kind != "f":
            raise BeamslError(f"segments: 'dtype' must be a float type, got {f32}")
        parts: dict[str, list[np.ndarray]] = {k: [] for k in (
            "start", "direction", "length", "radius", "power", "beam_id", "v0",
            "total_length", "beam_start", "parent")}
        attrs: dict[str, list[np.ndarray]] = {k: [] for k in self.attribute_names()}
        rel = self.start - cam
        parts["start"].append(rel)
        parts["direction"].append(self.direction)
        parts["length"].append(self.length)
        parts["radius"].append(self.radius)
        parts["power"].append(self.power)
        parts["beam_id"].append(self.beam_id)
        parts["v0"].append(np.zeros(n))
        parts["total_length"].append(self.length)
        parts["beam_start"].append(rel)
        parts["parent"].append(np.arange(n))
        for name in attrs:
            attrs[name].append(self.attributes.get(name, np.zeros(n)))
        if self.curves is not None and len(self.curves):
            c = self.curves
            cid = c.curve_of_vertex()
            j = np.flatnonzero(cid[:-1] == cid[1:])
            vec = c.vertices[j + 1] - c.vertices[j]
            seg_len = np.linalg.norm(vec, axis=1)
            cum = np.concatenate([[0.0], np.cumsum(seg_len)])
            v0 = cum[:-1] - cum[np.searchsorted(j, c.offsets[cid[j]])]
            total = c.path_length()
            keep = seg_len > 0.0
            j, vec, seg_len, v0 = j[keep], vec[keep], seg_len[keep], v0[keep]
            k = cid[j]
            parts["start"].append(c.vertices[j] - cam)
            parts["direction"].append(vec / seg_len[:, None])
            parts["length"].append(seg_len)
            parts["radius"].append(0.5 * (c.radius[j] + c.radius[j + 1]))
            parts["power"].append(0.5 * (c.power[j] + c.power[j + 1]))
            parts["beam_id"].append(c.beam_id[k])
            parts["v0"].append(v0)
            parts["total_length"].append(total[k])
            parts["beam_start"].append(c.vertices[c.offsets[k]] - cam)
            parts["parent"].append(n + k)
            for name in attrs:
                attrs[name].append(c.attributes[name][k])
        cat = {key: v[0] if len(v) == 1 else np.concatenate(v) for key, v in parts.items()}
        return Segments(
            start=cat["start"].astype(f32), direction=cat["direction"].astype(f32),
            length=cat["length"].astype(f32), radius=cat["radius"].astype(f32),
            power=cat["power"].astype(f32), beam_id=cat["beam_id"].astype(np.int32),
            v0=cat["v0"].astype(f32), total_length=cat["total_length"].astype(f32),
            beam_start=cat["beam_start"].astype(f32), parent=cat["parent"].astype(np.int32),
            attributes={k: (v[0] if len(v) == 1 else np.concatenate(v)).astype(f32)
                        for k, v in attrs.items()},
            camera_position=cam)

    @classmethod
    def concat(cls, parts: Sequence["Beams"]) -> "Beams":
        """One Beams holding every part's straight beams, then every part's curves."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls()
        names = parts[0].attribute_names()
        for i, p in enumerate(parts[1:], 1):
            if p.attribute_names() != names:
                raise BeamslError(f"cannot join beams with attributes {names} and, in part {i}, "
                                  f"{p.attribute_names()}")
        straight = [p for p in parts if p.n_straight]
        curved = [p.curves for p in parts if p.curves is not None and len(p.curves)]
        curves = None
        if curved:
            base = np.cumsum([0] + [len(c.vertices) for c in curved])
            offsets = np.concatenate([[0]] + [c.offsets[1:] + b for c, b in zip(curved, base)])
            curves = CurvedBeams(
                np.concatenate([c.vertices for c in curved]), offsets,
                np.concatenate([c.radius for c in curved]),
                np.concatenate([c.power for c in curved]),
                np.concatenate([c.beam_id for c in curved]),
                {k: np.concatenate([c.attributes[k] for c in curved]) for k in names})
        if not straight:
            return cls(curves=curves)
        return cls(np.concatenate([p.start for p in straight]),
                   np.concatenate([p.direction for p in straight]),
                   np.concatenate([p.length for p in straight]),
                   np.concatenate([p.radius for p in straight]),
                   np.concatenate([p.power for p in straight]),
                   np.concatenate([p.beam_id for p in straight]),
                   {k: np.concatenate([p.attributes[k] for p in straight]) for k in names},
                   curves)

    def subset(self, indices: Any) -> "Beams":
        """The beams at ``indices`` (ints over straight-then-curved, or a boolean mask);
        straight ones first, each group in the order given."""
        idx = np.asarray(indices)
        if idx.dtype == np.bool_:
            if idx.shape != (len(self),):
                raise BeamslError(f"a mask must have {len(self)} entries, got {idx.shape}")
            idx = np.flatnonzero(idx)
        if idx.size == 0:
            idx = idx.astype(np.int64)
        if idx.ndim != 1 or idx.dtype.kind not in "iu":
            raise BeamslError("beam indices must be a list of whole numbers")
        if np.any((idx < 0) | (idx >= len(self))):
            bad = int(idx[(idx < 0) | (idx >= len(self))][0])
            raise BeamslError(f"beam index {bad} is out of range (there are {len(self)} beams)")
        n = self.n_straight
        s = idx[idx < n]
        curves = None
        if self.curves is not None:
            curves = self.curves.subset(idx[idx >= n] - n)
        return Beams(self.start[s], self.direction[s], self.length[s], self.radius[s],
                     self.power[s], self.beam_id[s], {k: v[s] for k, v in self.attributes.items()},
                     curves)


# ------------------------------------------------------------------ the beam file

_STRAIGHT = ("start", "direction", "length", "radius", "power", "beam_id")
_CURVED = ("curve_vertices", "curve_offsets", "curve_radius", "curve_power", "curve_beam_id")


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    where = str(path)
    with open_limited(path, MAX_BEAM_FILE_BYTES, "beam file") as f:
        # only a zip reaches np.load: a bare .npy would be allocated from its header unchecked
        if f.read(4) not in (b"PK\x03\x04", b"PK\x05\x06"):
            raise BeamslError("not a beamsl beam file: expected an .npz archive of arrays",
                              where)
        f.seek(0)
        try:
            archive = np.load(f, allow_pickle=False)
        except OSError as err:
            reason = err.strerror or str(err)
            raise BeamslError(f"cannot read beam file: {reason}", where) from None
        except (ValueError, EOFError, zipfile.BadZipFile, NotImplementedError) as err:
            # NotImplementedError: zipfile's word for a compression method it cannot read
            raise BeamslError(f"not a beamsl beam file (.npz): {err}", where) from None
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise BeamslError("not a beamsl beam file: expected an .npz archive of arrays",
                              where)
        data: dict[str, np.ndarray] = {}
        with archive:
            check_npz(archive, where)  # before any array is allocated
            for key in archive.files:
                try:
                    data[key] = archive[key]
                except Exception as err:  # a damaged member: zlib, zip CRC or header errors
                    raise BeamslError(f"key '{key}' cannot be read: {err}", where) from None
    return data


def _numeric(data: dict[str, np.ndarray], key: str, where: str) -> np.ndarray:
    arr = data[key]
    if arr.dtype.kind not in "biuf":
        raise BeamslError(f"key '{key}' must hold numbers, got dtype {arr.dtype}", where)
    return arr


def load_beams(path: str | os.PathLike) -> Beams:
    """Read and validate a ``.npz`` beam file; errors name the file and the key at fault."""
    path = Path(path)
    where = str(path)
    data = _read_npz(path)
    if "format" not in data:
        raise BeamslError(f"missing key 'format' (expected '{FORMAT}')", where)
    fmt = data["format"]
    if fmt.dtype.kind not in "US" or fmt.shape != () or str(fmt) != FORMAT:
        raise BeamslError(f"key 'format' is {fmt!r}; this version reads '{FORMAT}'", where)
    for key in data:
        known = key == "format" or key in _STRAIGHT or key in _CURVED or (
            key.startswith("attr_") or key.startswith("curve_attr_"))
        if not known:
            raise BeamslError(f"unknown key '{key}' (known: format, {', '.join(_STRAIGHT)}, "
                              f"attr_<name>, {', '.join(_CURVED)}, curve_attr_<name>)", where)
    arrays = {k: _numeric(data, k, where) for k in data if k != "format"}
    try:
        curves = None
        if "curve_vertices" in arrays:
            if "curve_offsets" not in arrays:
                raise BeamslError("missing key 'curve_offsets' (needed with 'curve_vertices')")
            radius = arrays.get("curve_radius")
            if radius is None:
                fallback = arrays.get("radius")
                if fallback is None or np.ndim(fallback) != 0:
                    raise BeamslError("missing key 'curve_radius' (needed unless 'radius' is "
                                      "a single number)")
                radius = fallback
            curves = CurvedBeams(
                arrays["curve_vertices"], arrays["curve_offsets"], radius,
                arrays.get("curve_power", 1.0), arrays.get("curve_beam_id"),
                {k[len("curve_attr_"):]: v for k, v in arrays.items()
                 if k.startswith("curve_attr_")})
        else:
            stray = [k for k in arrays if k in _CURVED or k.startswith("curve_attr_")]
            if stray:
                raise BeamslError(f"key '{stray[0]}' is given without 'curve_vertices'")
        attrs = {k[len("attr_"):]: v for k, v in arrays.items() if k.startswith("attr_")}
        if "start" in arrays:
            missing = [k for k in _STRAIGHT[1:5] if k not in arrays]
            if missing:
                raise BeamslError(f"missing key '{missing[0]}' (needed with 'start')")
            return Beams(arrays["start"], arrays["direction"], arrays["length"],
                         arrays["radius"], arrays["power"], arrays.get("beam_id"), attrs, curves)
        stray = [k for k in ("direction", "length", "power", "beam_id") if k in arrays]
        stray += [f"attr_{k}" for k in attrs]
        if stray:
            raise BeamslError(f"key '{stray[0]}' is given without 'start'")
        return Beams(curves=curves)
    except BeamslError as err:
        raise BeamslError(err.message, where) from None


def save_beams(beams: Beams, path: str | os.PathLike) -> None:
    """Write ``beams`` to ``path`` atomically (a temporary file in the same folder, then
    ``os.replace``), in the format ``load_beams`` reads."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {
        "format": np.array(FORMAT), "start": beams.start, "direction": beams.direction,
        "length": beams.length, "radius": beams.radius, "power": beams.power,
        "beam_id": beams.beam_id}
    if beams.n_straight or beams.curves is None:
        arrays.update({f"attr_{k}": v for k, v in beams.attributes.items()})
    c = beams.curves
    if c is not None:
        arrays.update({"curve_vertices": c.vertices, "curve_offsets": c.offsets,
                       "curve_radius": c.radius, "curve_power": c.power,
                       "curve_beam_id": c.beam_id})
        arrays.update({f"curve_attr_{k}": v for k, v in c.attributes.items()})
    with atomic_output(path, "beam file") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
