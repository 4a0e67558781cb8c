"""beamsl's benchmark: run time against error on the standard scenes, with its peers.

    python -m benchmarks.bench            # the full run (about 10 minutes on 2 cores)
    python -m benchmarks.bench --quick    # 1-2 minutes
    python -m benchmarks.bench --plan smoke --json out.json   # seconds (the test's run)

For every configuration (scene, resolution, beam count, radius) it prints beamsl's time
(median of repeats after a warm-up render, so kernel compilation is excluded; cold
compilation is reported in its own table), the time split into binning and kernel, the
error, and each peer's time as a ratio to beamsl's (peer / beamsl: above 1, beamsl is
faster):

1. beamsl with every optimisation off (all pairs, no wedge test, nothing specialised or
   fused); when that would take
   longer than the plan's budget it is timed on a random subset of the beams and scaled by
   the exact (segment, tile) pair count, and the table says so;
2. the vectorised NumPy Equation 3 (only where pixels x beams fits the plan's budget);
3. the OpenCL ray marcher at equal error: the step count whose error against the
   quadrature matches beamsl's, found by doubling then bisection;
4. the hand-written C renderer (benchmarks/peers/beams_omp.c, gcc -O3 -march=native,
   OpenMP, AVX2): the same estimate as beamsl's physical shader (clipped chords included)
   with its own binning and 8-lane evaluation, compared whole render to whole render.

Per row also: hit pairs, evaluated lanes and lane efficiency (beamsl's and the C peer's),
beamsl's binning share and the row's peak memory (every row runs in a child process).
Also: an interactive-edit loop, the automatic radius's error against a filtered reference,

warm start-up (two fresh processes sharing one PoCL cache and one bytecode cache: cold,
then cache hit),
peak memory of the dense scene (its configurations run in child processes), and whether
PoCL's compiled kernels use vector registers (objdump on the binaries in $POCL_CACHE_DIR).
Writes a Markdown report (``--markdown``), the raw numbers (``--json``) and a PNG plot of
time against error (``--plot``; needs matplotlib, the ``bench`` extra).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import beamsl  # noqa: E402
from beamsl.renderer.opencl import forget_prepared  # noqa: E402

from benchmarks import scenes  # noqa: E402

TILE = beamsl.RenderOptions().tile  # the default tile size, so beamsl and hand C share it
OPTIMISED = dict(binning=True, specialise=True)
UNOPTIMISED = dict(binning=False, specialise=False)


@dataclass(frozen=True)
class Config:
    """One row of the table."""

    scene: str
    width: int
    height: int
    count: int
    radius_scale: float = 1.0

    @property
    def label(self) -> str:
        r = "" if self.radius_scale == 1.0 else f" r x{self.radius_scale:g}"
        return f"{self.scene} {self.width}x{self.height} {_count(self.count)}{r}"


@dataclass(frozen=True)
class Plan:
    """What a run measures and how long each peer may take."""

    name: str
    configs: tuple[Config, ...]
    numpy_pairs: float          # NumPy runs where pixels x beams is at most this
    unopt_seconds: float        # the unoptimised baseline is subset-scaled beyond this
    max_steps: int = 1 << 14    # the ray marcher's search stops here
    startup_size: tuple[int, int, int] = (64, 36, 500)
    ablation_size: tuple[int, int, int] = (1280, 720, 10000)
    edit_size: tuple[int, int, int] = (640, 360, 10000)
    edit_repeats: int = 10
    # the filtered-reference accuracy of the automatic radius: image side, quadrature rays
    # per pixel side, beam counts
    accuracy: tuple[int, int, tuple[int, ...]] = (128, 8, (1000, 10000, 100000, 1000000))
    isolate: bool = True        # every row in a child process (its own peak memory); else dense only


def _c(scene: str, res: tuple[int, int], counts: Sequence[int],
       scales: Sequence[float] = (1.0,)) -> list[Config]:
    return [Config(scene, res[0], res[1], n, s) for n in counts for s in scales]


LOW, HD, FHD = (320, 180), (1280, 720), (1920, 1080)
PLANS = {
    "smoke": Plan("smoke", tuple(_c("spot", (64, 36), [200, 800]) + _c("curved", (64, 36), [60])
                                 + _c("dense", (96, 54), [3000])),
                  numpy_pairs=2e6, unopt_seconds=0.3, max_steps=1 << 12,
                  startup_size=(32, 18, 100), ablation_size=(64, 36, 200),
                  edit_size=(64, 36, 500), edit_repeats=3, accuracy=(16, 2, (300,)),
                  isolate=False),
    "quick": Plan("quick", tuple(_c("spot", LOW, [1000, 10000]) + _c("spot", HD, [10000])
                                 + _c("curved", LOW, [1000, 4000]) + _c("dense", HD, [100000])),
                  numpy_pairs=6e7, unopt_seconds=3.0, accuracy=(128, 8, (1000, 10000, 100000))),
    "full": Plan("full", tuple(_c("spot", LOW, [1000, 10000, 100000, 1000000])
                               + _c("spot", LOW, [10000], [0.5, 2.0, 4.0])
                               + _c("spot", HD, [1000, 10000, 100000, 1000000])
                               + _c("curved", LOW, [1000, 4000, 16000])
                               + _c("curved", HD, [1000])
                               + _c("dense", HD, [10000, 100000, 1000000])
                               + _c("dense", FHD, [100000, 1000000])),
                 numpy_pairs=1e8, unopt_seconds=10.0),
}
SCENES: dict[str, Any] = {"spot": scenes.SpotFog(), "curved": scenes.CurvedArt(),
                          "dense": scenes.DenseThin()}


@dataclass
class Timing:
    """Median times (seconds) of one beamsl render configuration."""

    total: float
    bin: float
    kernel: float
    pairs: int
    segments: int
    repeats: int


@dataclass
class Row:
    """Everything measured for one configuration; None where not measured."""

    config: Config
    radius: float
    error: float | None
    beamsl: Timing
    unopt_s: float | None = None
    unopt_scaled_from: float | None = None   # fraction of beams actually timed
    numpy_s: float | None = None
    numpy_error: float | None = None
    march_steps: int | None = None
    march_s: float | None = None
    march_error: float | None = None
    handc_s: float | None = None             # hand C whole render (rays, binning, evaluation)
    handc_bin_s: float | None = None
    handc_ratio: float | None = None         # hand C / beamsl whole render, paired runs
    handc_error: float | None = None
    handc_rel_l2: float | None = None        # hand C image against beamsl's, whole image
    handc_lanes: int | None = None
    hits: int | None = None                  # (pixel, beam) pairs with a sample (hand C's count)
    beamsl_lanes: int | None = None          # lanes beamsl's kernel evaluates
    beamsl_lanes_source: str | None = None   # "stats" or "host model"
    max_rss_mb: float | None = None
    notes: list[str] = field(default_factory=list)


def _median_timing(runs: list[dict[str, Any]]) -> Timing:
    med = lambda key: float(np.median([r[key] for r in runs]))  # noqa: E731
    return Timing(med("total_s"), med("bin_s"), med("render_s"), int(runs[-1]["pairs"]),
                  int(runs[-1]["segments"]), len(runs))


def _repeat(run: Callable[[], tuple[Any, float]], quick_s: float = 3.0,
            slow_s: float = 15.0) -> list[tuple[Any, float]]:
    """Run once; again twice more if it was quick, once more if it was not slow."""
    out = [run()]
    extra = 2 if out[0][1] < quick_s else 1 if out[0][1] < slow_s else 0
    out += [run() for _ in range(extra)]
    return out


class Bench:
    """Shared state of one run: compiled shaders, references, cold-compile records."""

    def __init__(self, plan: Plan, log: Callable[[str], None]) -> None:
        self.plan = plan
        self.log = log
        self.shaders: dict[str, beamsl.Shader] = {}
        self.cold: list[dict[str, Any]] = []
        self.binaries: dict[str, str] = {}
        self.march_cache: dict[tuple[int, int], dict[int, tuple[float, float]]] = {}
        self.march_curves: dict[str, list[tuple[int, float, float]]] = {}
        self.references: dict[tuple[int, int, int], np.ndarray] = {}

    def shader(self, scene: Any) -> beamsl.Shader:
        """The scene's shader, compiled once per run."""
        if scene.name not in self.shaders:
            self.shaders[scene.name] = beamsl.compile(scene.shader_source)
        return self.shaders[scene.name]

    def render(self, scene: Any, beams: beamsl.Beams, cam: beamsl.Camera,
               opts: dict[str, bool]) -> beamsl.RenderResult:
        """One beamsl render with ``opts`` (OPTIMISED or UNOPTIMISED)."""
        options = beamsl.RenderOptions(tile=TILE, **opts)
        # a whole render each time, binning included: an edit loop's reuse is timed apart
        forget_prepared()
        return beamsl.render(self.shader(scene), beams, cam, scene.medium, options=options)

    def warm_up(self, scene: Any, beams: beamsl.Beams, cam: beamsl.Camera,
                opts: dict[str, bool]) -> None:
        """Render a few beams at this resolution so that every kernel this configuration
        launches is built; the first time a kernel variant is seen, record its cold cost."""
        tiny = beams.subset(np.arange(min(len(beams), 8)))
        key = f"{scene.name} {'optimised' if opts['binning'] else 'unoptimised'}"
        seen = {c["kernel"] for c in self.cold}
        before = kernel_binaries()
        start = time.perf_counter()
        first = self.render(scene, tiny, cam, opts)
        first_s = time.perf_counter() - start
        if key not in seen:
            start = time.perf_counter()
            self.render(scene, tiny, cam, opts)
            again_s = time.perf_counter() - start
            self.cold.append(dict(kernel=key, build_s=first.stats["build_s"],
                                  first_render_s=first_s, warm_render_s=again_s,
                                  resolution=f"{cam.width}x{cam.height}"))
        for path in sorted(kernel_binaries() - before):
            self.binaries.setdefault(path, f"{key} ({cam.width}x{cam.height})")

    def time_beamsl(self, scene: Any, beams: beamsl.Beams, cam: beamsl.Camera,
                    opts: dict[str, bool]) -> tuple[Timing, np.ndarray, dict[str, Any]]:
        """Median timing of warm renders, the last image and its stats."""
        self.warm_up(scene, beams, cam, opts)

        def run() -> tuple[Any, float]:
            res = self.render(scene, beams, cam, opts)
            return res, res.stats["total_s"]

        runs = _repeat(run)
        return _median_timing([r.stats for r, _ in runs]), runs[-1][0].image, runs[-1][0].stats

    def unoptimised(self, scene: Any, beams: beamsl.Beams, cam: beamsl.Camera,
                    row: Row) -> None:
        """Peer 1, subset-scaled by the pair count when the full run would be too slow."""
        rng = np.random.default_rng(7)
        self.warm_up(scene, beams, cam, UNOPTIMISED)
        probe_n = min(len(beams), 64)
        probe = self.render(scene, beams.subset(np.sort(rng.permutation(len(beams))[:probe_n])),
                            cam, UNOPTIMISED)
        predicted = probe.stats["render_s"] * len(beams) / probe_n
        if predicted <= self.plan.unopt_seconds:
            timing, _, _ = self.time_beamsl(scene, beams, cam, UNOPTIMISED)
            row.unopt_s = timing.total
            return
        n = max(probe_n, int(len(beams) * self.plan.unopt_seconds / predicted))
        subset = beams.subset(np.sort(rng.permutation(len(beams))[:n]))
        timing, _, _ = self.time_beamsl(scene, subset, cam, UNOPTIMISED)
        full_pairs = len(beams.segments(cam.position)) * timing.pairs // timing.segments
        row.unopt_s = timing.total * full_pairs / timing.pairs
        row.unopt_scaled_from = n / len(beams)

    def reference(self, scene: scenes.SpotFog, cam: beamsl.Camera, stride: int) -> np.ndarray:
        """The quadrature on the error subsample (kept for the run, cached on disk)."""
        key = (cam.width, cam.height, stride)
        if key not in self.references:
            start = time.perf_counter()
            self.references[key] = scene.reference(cam.width, cam.height, stride)
            self.log(f"  reference {cam.width}x{cam.height}/{stride}: "
                     f"{time.perf_counter() - start:.1f} s")
        return self.references[key]

    def march(self, scene: scenes.SpotFog, cam: beamsl.Camera, steps: int,
              ref: np.ndarray, stride: int) -> tuple[float, float]:
        """(error, seconds) of the ray marcher at ``steps`` (cached per resolution)."""
        from benchmarks.peers.raymarch import render_raymarch
        cache = self.march_cache.setdefault((cam.width, cam.height), {})
        if steps not in cache:
            start = time.perf_counter()
            image = render_raymarch(cam, scene.light, scene.peer_medium, steps).image
            seconds = time.perf_counter() - start
            cache[steps] = (scenes.rel_l2(scenes.subsample(image, stride), ref), seconds)
        return cache[steps]

    def equal_error_march(self, scene: scenes.SpotFog, cam: beamsl.Camera, target: float,
                          ref: np.ndarray, stride: int, row: Row) -> None:
        """Peer 3: the fewest steps (to within 3%) whose error is at most ``target``."""
        from benchmarks.peers.raymarch import render_raymarch
        before = kernel_binaries()
        self.march(scene, cam, 1, ref, stride)  # builds the kernel outside any timing
        for path in sorted(kernel_binaries() - before):
            self.binaries.setdefault(path, f"ray marcher ({cam.width}x{cam.height})")
        hi = 8
        while self.march(scene, cam, hi, ref, stride)[0] > target:
            if hi >= self.plan.max_steps:
                row.notes.append(f"ray marcher above beamsl's error at {hi} steps")
                return
            hi *= 2
        lo = hi // 2
        while hi - lo > max(1, hi // 32):
            mid = (lo + hi) // 2
            if self.march(scene, cam, mid, ref, stride)[0] <= target:
                hi = mid
            else:
                lo = mid

        def run() -> tuple[Any, float]:
            start = time.perf_counter()
            render_raymarch(cam, scene.light, scene.peer_medium, hi)
            return None, time.perf_counter() - start

        row.march_steps = hi
        row.march_error = self.march(scene, cam, hi, ref, stride)[0]
        row.march_s = float(np.median([s for _, s in _repeat(run)]))

    def hand_c(self, scene: Any, beams: beamsl.Beams, cam: beamsl.Camera, image: np.ndarray,
               ref: np.ndarray | None, stride: int, row: Row) -> None:
        """Peer 4, whole render against whole render (its binning included)."""
        from benchmarks.peers.hand_c import render_hand_c
        medium = scene.peer_medium
        # On a shared machine the load drifts, so where beamsl is quick enough it is timed
        # again alternating with the C peer, and the ratio is the median of the pairs.
        pairs = 3 if row.beamsl.total < 3.0 else 2 if row.beamsl.total < 15.0 else 0
        render_hand_c(beams, cam, medium)  # builds the library and warms its pages
        runs, ratios = [], []
        for _ in range(max(pairs, 1)):
            mine = (self.render(scene, beams, cam, OPTIMISED).stats["total_s"] if pairs
                    else row.beamsl.total)
            result = render_hand_c(beams, cam, medium)
            runs.append(result)
            ratios.append(result.seconds / mine)
        result = runs[-1]
        row.handc_s = float(np.median([r.seconds for r in runs]))
        row.handc_bin_s = float(np.median([r.bin_s for r in runs]))
        row.handc_ratio = float(np.median(ratios))
        row.handc_lanes, row.hits = result.lanes, result.hits
        row.handc_rel_l2 = scenes.rel_l2(result.image, image)
        if ref is not None:
            row.handc_error = scenes.rel_l2(scenes.subsample(result.image, stride), ref)

    def beamsl_lanes(self, beams: beamsl.Beams, cam: beamsl.Camera, stats: dict[str, Any],
                     row: Row) -> None:
        """Lanes beamsl's kernel evaluates: its own count where its stats give one, else the
        host model of its kernel (the tile lists of beamsl.renderer.binning, blocks of
        RenderOptions.lanes pixels, those failing the wedge test skipped); None when neither
        is available (a renamed function, a curved scene)."""
        for key in ("evaluated_lanes", "lanes_evaluated"):
            if isinstance(stats.get(key), (int, np.integer)):
                row.beamsl_lanes, row.beamsl_lanes_source = int(stats[key]), "stats"
                return
        try:
            from beamsl.compiler.opencl_kernel import BLOCKS
            from beamsl.renderer import binning
            from benchmarks.peers.hand_c import wedge_lanes
            seg = beams.segments(cam.position)
            bins = binning.bin_segments(seg, cam, tile=TILE)
            normal, bound = binning.beam_wedges(seg.start, seg.direction, seg.length,
                                                seg.radius)
            wedges = np.concatenate([normal, bound[:, None]], axis=1)
            lanes = beamsl.RenderOptions().lanes
            row.beamsl_lanes = wedge_lanes(cam, TILE, BLOCKS[lanes], bins.tile_offsets,
                                           bins.tile_items, wedges)
            row.beamsl_lanes_source = "host model"
        except (ImportError, AttributeError, KeyError, TypeError, ValueError) as exc:
            row.notes.append(f"beamsl lanes not counted ({type(exc).__name__}: {exc})"[:120])

    def numpy_peer(self, scene: Any, beams: beamsl.Beams, cam: beamsl.Camera,
                   ref: np.ndarray | None, stride: int, row: Row) -> None:
        """Peer 2, only where it runs in the plan's budget."""
        from benchmarks.peers.numpy_eq3 import render_numpy
        if cam.width * cam.height * len(beams) > self.plan.numpy_pairs:
            return
        start = time.perf_counter()
        image = render_numpy(beams, cam, scene.peer_medium)
        row.numpy_s = time.perf_counter() - start
        if ref is not None:
            row.numpy_error = scenes.rel_l2(scenes.subsample(image, stride), ref)

    def run_config(self, cfg: Config) -> Row:
        """Measure one configuration (beamsl and every peer that renders its scene)."""
        scene = SCENES[cfg.scene]
        cam = scenes.camera(cfg.width, cfg.height)
        radius = scene.radius(cfg.count, cfg.radius_scale)
        stride = scenes.stride_for(cfg.width)
        beams = scene.beams(cfg.count, radius)
        timing, image, last_stats = self.time_beamsl(scene, beams, cam, OPTIMISED)
        row = Row(cfg, radius, None, timing)
        row.max_rss_mb = peak_rss_mb()
        ref = None
        if cfg.scene == "spot":
            ref = self.reference(scene, cam, stride)
        elif cfg.scene == "curved":
            n_ref = cfg.count * scene.reference_factor
            big = scene.beams(n_ref, scene.radius(n_ref, cfg.radius_scale))
            self.warm_up(scene, big, cam, OPTIMISED)
            ref = scenes.subsample(self.render(scene, big, cam, OPTIMISED).image, stride)
            row.notes.append(f"error vs {_count(n_ref)} curves")
        if ref is not None:
            row.error = scenes.rel_l2(scenes.subsample(image, stride), ref)
        main_radius = cfg.radius_scale == 1.0  # radius-sweep rows: beamsl and (3), (4) only
        if main_radius:
            self.unoptimised(scene, beams, cam, row)
        if cfg.scene in ("spot", "dense"):
            if main_radius:
                self.numpy_peer(scene, beams, cam, ref, stride, row)
            self.hand_c(scene, beams, cam, image, ref, stride, row)
            self.beamsl_lanes(beams, cam, last_stats, row)
        if cfg.scene == "spot" and row.error is not None:
            self.equal_error_march(scene, cam, row.error, ref, stride, row)
        return row


def peak_rss_mb() -> float:
    """This process's peak resident memory in MB: VmHWM, which (unlike ru_maxrss) starts
    afresh at exec, so a child's figure is its own."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def kernel_binaries() -> set[str]:
    """PoCL's compiled kernel libraries under $POCL_CACHE_DIR."""
    root = os.environ.get("POCL_CACHE_DIR")
    if not root or not os.path.isdir(root):
        return set()
    return {str(p) for p in Path(root).rglob("*.so")}


def _builtin_name(symbol: str) -> str | None:
    """``select`` for PoCL's mangled ``_Z10_cl_selectDv16_f...``; None for other symbols."""
    m = re.match(r"_Z(\d+)(_cl_\w+)", symbol)
    return m.group(2)[4:int(m.group(1))] if m else None


def vector_report(binaries: dict[str, str]) -> list[dict[str, Any]]:
    """Per kernel binary: zmm / ymm / xmm instruction counts and out-of-line builtin calls."""
    objdump = shutil.which("objdump")
    out = []
    for path, label in sorted(binaries.items(), key=lambda kv: kv[1]):
        entry: dict[str, Any] = dict(kernel=label, binary=os.path.relpath(
            path, os.environ.get("POCL_CACHE_DIR", "/")))
        if objdump is None:
            entry["note"] = "objdump not found: not checked"
            out.append(entry)
            continue
        text = subprocess.run([objdump, "-d", "--no-show-raw-insn", path],
                              capture_output=True, text=True).stdout
        lines = [ln for ln in text.splitlines() if re.match(r"\s+[0-9a-f]+:\t", ln)]
        entry.update(instructions=len(lines),
                     zmm=sum("%zmm" in ln for ln in lines),
                     ymm=sum("%ymm" in ln for ln in lines),
                     xmm=sum("%xmm" in ln for ln in lines))
        called = [m.group(1) for ln in lines if (m := re.search(r"call\s+\S+\s+<([^>+]+)>", ln))]
        builtins = Counter(_builtin_name(c) for c in called if _builtin_name(c))
        entry["builtin_calls"] = sum(builtins.values())
        entry["other_calls"] = len(called) - entry["builtin_calls"]
        entry["top_calls"] = ", ".join(f"{name} x{n}" for name, n in builtins.most_common(6))
        out.append(entry)
    return out


def startup_child(size: tuple[int, int, int]) -> None:
    """Body of a start-up process: import, compile, render a tiny spot scene; prints JSON."""
    start = time.perf_counter()
    warnings.simplefilter("ignore")
    scene = scenes.SpotFog()
    shader = beamsl.compile(scene.shader_source)
    width, height, count = size
    result = beamsl.render(shader, scene.beams(count, scene.radius(count)),
                           scenes.camera(width, height), scene.medium)
    print(json.dumps(dict(render_s=result.stats["total_s"], build_s=result.stats["build_s"],
                          in_process_s=time.perf_counter() - start)))


def warm_startup(size: tuple[int, int, int]) -> list[dict[str, Any]]:
    """Two fresh processes sharing an empty PoCL cache and an empty bytecode cache (as an
    installed package has its modules compiled; $PYTHONDONTWRITEBYTECODE, which this
    sandbox sets, is dropped): the first builds both, the second hits."""
    out = []
    with tempfile.TemporaryDirectory(prefix="beamsl-pocl-") as cache:
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        env.update(POCL_CACHE_DIR=cache, PYTHONPYCACHEPREFIX=os.path.join(cache, "pyc"))
        for label in ("first process (empty PoCL cache)", "second process (PoCL cache hit)"):
            start = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "benchmarks.bench", "--startup-child",
                                   ",".join(map(str, size))], cwd=REPO, env=env,
                                  capture_output=True, text=True)
            wall = time.perf_counter() - start
            if proc.returncode != 0:
                raise RuntimeError(f"start-up child failed:\n{proc.stderr}")
            data = json.loads(proc.stdout.strip().splitlines()[-1])
            out.append(dict(process=label, wall_s=wall, **data))
    return out


JITTER_SHADER = """\
// a per-beam hue and weight: per-beam values the pre-pass computes once per beam
shader jitter(float amount = 0.3)
{
    float j = noise(float(beamID) * 0.37 + amount);
    color tint = color(0.5 + 0.5 * sin(j * 6.0), 0.5 + 0.5 * cos(j * 4.0),
                       0.5 + 0.5 * sin(j * 9.0));
    float w = pow(radius * 40.0, 0.5);
    fb = tint * w * exp(-sigma_t * v);
}
"""


def ablation(size: tuple[int, int, int], repeats: int = 3) -> list[dict[str, Any]]:
    """Kernel and total time of the spot scene with one render optimisation left out at a
    time (``RenderOptions.passes``; binning off is column (1) of the main table)."""
    from beamsl.compiler.optimise import RENDER_PASSES
    width, height, count = size
    scene = scenes.SpotFog()
    cam = scenes.camera(width, height)
    beams = scene.beams(count, scene.radius(count))
    cases = [("physical", scene.shader_source, "all passes", RENDER_PASSES),
             ("physical", scene.shader_source, "without fuse",
              tuple(p for p in RENDER_PASSES if p != "fuse")),
             ("physical", scene.shader_source, "without specialise (medium as arguments)",
              tuple(p for p in RENDER_PASSES if p != "specialise")),
             ("jitter", JITTER_SHADER, "all passes", RENDER_PASSES),
             ("jitter", JITTER_SHADER, "without hoist",
              tuple(p for p in RENDER_PASSES if p != "hoist"))]
    shaders = {name: beamsl.compile(src) for name, src, _, _ in cases}
    times: dict[int, list[tuple[float, float]]] = {i: [] for i in range(len(cases))}
    for rep in range(repeats + 1):  # taken in turn, the first round a warm-up
        for i, (name, _, _, passes) in enumerate(cases):
            result = beamsl.render(shaders[name], beams, cam, scene.medium,
                                   options=beamsl.RenderOptions(passes=passes))
            if rep:
                times[i].append((result.stats["render_s"], result.stats["total_s"]))
    out = []
    for i, (name, _, label, _) in enumerate(cases):
        kernel, total = np.median(np.array(times[i]), axis=0)
        base = np.median([t[0] for t in times[0 if name == "physical" else 3]])
        out.append(dict(shader=name, variant=label, kernel_s=float(kernel),
                        total_s=float(total), kernel_ratio=float(kernel / base),
                        size=f"{width}x{height}, {count} beams"))
    return out


EDIT_SHADER = """\
// the physical shader with an interactive gain: a kernel argument, so an edit rebuilds nothing
shader edit_gain(float gain = 1 [[ float min = 0, float max = 4, interactive ]])
{
    ft = gain * ft;
}
"""


def edit_loop(size: tuple[int, int, int], repeats: int) -> dict[str, Any]:
    """An interactive parameter edit: the spot scene re-rendered with a new ``gain`` each
    time, warm (the first render builds the kernel); the median wall time of ``repeats``
    ``beamsl.render`` calls and of their ``total_s``."""
    width, height, count = size
    scene = scenes.SpotFog()
    cam = scenes.camera(width, height)
    beams = scene.beams(count, scene.radius(count))
    shader = beamsl.compile(EDIT_SHADER)
    beamsl.render(shader, beams, cam, scene.medium, params={"gain": 1.0})
    walls, totals = [], []
    for i in range(repeats):
        start = time.perf_counter()
        res = beamsl.render(shader, beams, cam, scene.medium, params={"gain": 1.0 + 0.1 * i})
        walls.append(time.perf_counter() - start)
        totals.append(res.stats["total_s"])
    # the live page's progressive edit (beamsl.io.serve.Session.plan): an estimate from
    # every n-th beam first, n so that it meets the budget, then the whole image
    from beamsl.io.serve import PREVIEW_BUDGET_S, estimate_parts
    parts = estimate_parts(float(np.median(walls)), PREVIEW_BUDGET_S)
    firsts, fulls = [], []
    for i in range(repeats + 1):  # the first builds nothing but bins both parts
        start = time.perf_counter()
        steps = beamsl.render_progressive(shader, beams, cam, scene.medium,
                                          params={"gain": 1.0 + 0.1 * i}, parts=parts)
        next(steps)
        first = time.perf_counter() - start
        next(steps)
        if i:
            firsts.append(first)
            fulls.append(time.perf_counter() - start)
    return dict(size=f"{width}x{height}, {_count(count)} beams", repeats=repeats,
                wall_s=float(np.median(walls)), total_s=float(np.median(totals)),
                min_wall_s=float(min(walls)), parts=parts,
                first_s=float(np.median(firsts)), progressive_s=float(np.median(fulls)))


def auto_radius_accuracy(size: int, samples: int, counts: Sequence[int],
                         filter_name: str = "gaussian") -> list[dict[str, Any]]:
    """The default render's error against the filtered float64 reference: the spot in fog
    at ``size`` x ``size``, beams with the automatic radius (``radius=None``), the film's
    ``filter_name`` filter; the reference is benchmarks.accuracy's sub-pixel quadrature
    developed with the same filter (beamsl.renderer.film)."""
    from beamsl.generation.spot import spot_light_beams
    from beamsl.renderer import film

    from benchmarks.accuracy import sub_reference
    scene = scenes.SpotFog()
    cam = scenes.camera(size, size)
    ref = film.develop(sub_reference(scene, size, samples), size, size, filter_name, 0.5,
                       samples)
    shader = beamsl.compile(scene.shader_source)
    options = beamsl.RenderOptions(filter=filter_name)
    lt = scene.light
    out = []
    for count in counts:
        start = time.perf_counter()
        beams = spot_light_beams(lt.position, lt.direction, lt.cone_angle, lt.power, count,
                                 None, bounds=scene.bounds, seed=1, camera=cam)
        image = beamsl.render(shader, beams, cam, scene.medium, options=options).image
        out.append(dict(count=count, size=f"{size}x{size}", filter=filter_name,
                        radius=float(np.median(beams.radius)),
                        error=scenes.rel_l2(image, ref), seconds=time.perf_counter() - start))
    return out


def run_child_config(cfg: Config, plan: Plan, bench: "Bench") -> Row:
    """Measure ``cfg`` in a fresh process (so its peak memory is its own); its cold-compile
    records, kernel binaries and ray-marcher points join ``bench``'s."""
    proc = subprocess.run([sys.executable, "-m", "benchmarks.bench", "--plan", plan.name,
                           "--child-config", json.dumps(asdict(cfg))], cwd=REPO,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"child for {cfg.label} failed:\n{proc.stderr}")
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    seen = {c["kernel"] for c in bench.cold}
    bench.cold += [c for c in data["cold"] if c["kernel"] not in seen]
    for path, label in data["binaries"].items():
        bench.binaries.setdefault(path, label)
    for res, points in data.get("march", {}).items():
        w, h = (int(x) for x in res.split("x"))
        cache = bench.march_cache.setdefault((w, h), {})
        for steps, err, seconds in points:
            cache.setdefault(int(steps), (float(err), float(seconds)))
    return row_from_dict(data["row"])


def row_to_dict(row: Row) -> dict[str, Any]:
    """A row as JSON-ready data."""
    return asdict(row)


def row_from_dict(data: dict[str, Any]) -> Row:
    """The inverse of ``row_to_dict``."""
    d = dict(data)
    d["config"] = Config(**d["config"])
    d["beamsl"] = Timing(**d["beamsl"])
    return Row(**d)


def _count(n: int) -> str:
    """4000 -> '4e3', 16000 -> '1.6e4', 480 -> '480'."""
    if n < 1000:
        return str(n)
    exp = int(math.floor(math.log10(n)))
    return f"{n / 10 ** exp:.2g}e{exp}"


def _ms(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    ms = seconds * 1e3
    return f"{ms:.3g}" if ms < 1e3 else f"{ms:.0f}"


def _ratio(peer: float | None, mine: float) -> str:
    if peer is None or not mine > 0:
        return "-"
    r = peer / mine
    return f"{r:.3g}x" if r < 100 else f"{r:.0f}x"


def _err(e: float | None) -> str:
    return "-" if e is None else f"{e:.4f}"


def _eff(hits: int | None, lanes: int | None) -> str:
    return "-" if not hits or not lanes else f"{hits / lanes:.0%}"


def results_table(rows: list[Row]) -> list[str]:
    """The main table, one line per configuration (Markdown)."""
    head = ("| scene | res | beams | radius | error | beamsl ms | bin ms | bin share | kernel ms "
            "| pairs | hits | beamsl lanes | beamsl lane eff | C lanes eff | peak MB | n "
            "| (1) unopt | (2) NumPy | (3) march steps | (3) march | (4) hand C ms "
            "| (4) hand C / beamsl | notes |")
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    for row in rows:
        c, t = row.config, row.beamsl
        notes = list(row.notes)
        if row.unopt_scaled_from is not None:
            notes.append(f"(1) timed on {row.unopt_scaled_from:.3g} of the beams, "
                         f"scaled by pair count")
        if row.handc_rel_l2 is not None:
            notes.append(f"(4) image vs beamsl {row.handc_rel_l2:.1e} rel L2")
        lanes = row.beamsl_lanes
        out.append(
            f"| {c.scene} | {c.width}x{c.height} | {_count(c.count)} | {row.radius:.4g} "
            f"| {_err(row.error)} | {_ms(t.total)} | {_ms(t.bin)} "
            f"| {t.bin / t.total:.0%} | {_ms(t.kernel)} "
            f"| {t.pairs:.3g} | {_sci(row.hits)} | {_sci(lanes)} | {_eff(row.hits, lanes)} "
            f"| {_eff(row.hits, row.handc_lanes)} "
            f"| {'-' if row.max_rss_mb is None else f'{row.max_rss_mb:.0f}'} "
            f"| {t.repeats} | {_ratio(row.unopt_s, t.total)} "
            f"| {_ratio(row.numpy_s, t.total)} | {row.march_steps or '-'} "
            f"| {_ratio(row.march_s, t.total)} | {_ms(row.handc_s)} "
            f"| {_ratio(row.handc_ratio, 1.0)} | {'; '.join(notes)} |")
    return out


def _sci(n: int | None) -> str:
    return "-" if n is None else f"{n:.3g}"


def table(header: Sequence[str], body: Sequence[Sequence[Any]]) -> list[str]:
    """A Markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(x) for x in line) + " |" for line in body]
    return out


def target_lines(rows: list[Row]) -> list[str]:
    """The issue's three targets, checked against the rows that speak to them."""
    out = []
    hd = [r for r in rows if (r.config.width, r.config.height) == HD and r.config.count == 100000
          and r.unopt_s is not None]
    for r in hd:
        ratio = r.unopt_s / r.beamsl.total
        out.append(f"- >= 20x faster than (1) at 1e5 beams 1280x720 ({r.config.scene}): "
                   f"{ratio:.1f}x -> {'met' if ratio >= 20 else 'NOT met'}"
                   + (" (1) subset-scaled" if r.unopt_scaled_from is not None else ""))
    hc = [(r.handc_ratio, r) for r in rows if r.handc_ratio]
    if hc:
        worst, wrow = min(hc, key=lambda x: x[0])
        best, brow = max(hc, key=lambda x: x[0])
        out.append(f"- hand C / beamsl, whole render (binning included): from {worst:.2f} "
                   f"({wrow.config.label}) to {best:.2f} ({brow.config.label}); within "
                   f"1.5x (>= 0.67) in {sum(x >= 1 / 1.5 for x, _ in hc)} of {len(hc)} rows")
        big = [(x, r) for x, r in hc if r.config.scene in ("spot", "dense")
               and r.config.count >= 10000 and (r.config.width, r.config.height) in (HD, FHD)]
        if big:
            out.append(f"  spot and dense rows at 1e4-1e6 beams, 1280x720 and 1920x1080: "
                       f"{sum(x >= 1 / 1.5 for x, _ in big)} of {len(big)} within 1.5x")
    for r in rows:
        if r.config.scene == "dense" and r.config.count >= 1000000 and r.max_rss_mb:
            out.append(f"- 1e6 beams at {r.config.width}x{r.config.height} within 1 GB: peak "
                       f"RSS {r.max_rss_mb:.0f} MB -> "
                       f"{'met' if r.max_rss_mb <= 1024 else 'NOT met'}")
    rm = [(r.march_s / r.beamsl.total, r) for r in rows if r.march_s]
    if rm:
        out.append(f"- faster than (3) at equal error: ray marcher / beamsl from "
                   f"{min(x for x, _ in rm):.2f} to {max(x for x, _ in rm):.2f}; beamsl faster "
                   f"in {sum(x > 1 for x, _ in rm)} of {len(rm)} rows")
        for x, r in rm:
            if x <= 1:
                out.append(f"  the ray marcher is faster at {r.config.label}: {x:.2f}x "
                           f"({r.march_steps} steps, {_ms(r.march_s)} ms, error "
                           f"{_err(r.march_error)}; beamsl {_ms(r.beamsl.total)} ms, error "
                           f"{_err(r.error)}, lane efficiency "
                           f"{_eff(r.hits, r.beamsl_lanes)})")
    return out


def report(plan: Plan, rows: list[Row], cold: list[dict[str, Any]],
           startup: list[dict[str, Any]], vectors: list[dict[str, Any]],
           machine: str, ablations: list[dict[str, Any]] | None = None,
           edit: dict[str, Any] | None = None,
           accuracy: list[dict[str, Any]] | None = None) -> list[str]:
    """The whole report as Markdown lines."""
    out = [f"## beamsl benchmark, plan '{plan.name}'", "", machine, "",
           "Times are milliseconds, medians of n repeats after a warm-up. Ratios are peer time "
           "/ beamsl time (above 1: beamsl is faster); (4) is the median "
           "ratio of beamsl and C runs taken in turn, whole render against whole render "
           "(below 1: hand C is faster). Hits: (pixel, beam) pairs with a sample (counted by "
           "the hand C peer, the same estimate); lane efficiency: hits / evaluated lanes "
           "(beamsl's from its stats or, where it reports none, the host model of its kernel: "
           "16-pixel blocks of its tile lists that pass the wedge test); bin share: beamsl's "
           "binning / its total; peak MB: the child process's VmHWM after beamsl's renders "
           "(Python and PoCL included). Errors are "
           "relative L2 on the pixel subsample (stride " + ", ".join(
               sorted({f"{c.width}: {scenes.stride_for(c.width)}" for c in plan.configs}))
           + "). '-': not run (NumPy beyond its budget; peers that cannot render the scene).",
           ""]
    out += results_table(rows)
    out += ["", "Targets:"] + target_lines(rows)
    if edit or startup:
        out += ["", "Interactive edit and start-up:", ""]
        body = []
        if edit:
            body.append([f"edit loop: an interactive parameter edit re-renders "
                         f"{edit['size']} (warm, median of {edit['repeats']})",
                         f"{edit['wall_s'] * 1e3:.0f} ms wall ({edit['total_s'] * 1e3:.0f} ms "
                         f"render total, best {edit['min_wall_s'] * 1e3:.0f} ms)",
                         "< 50 ms"])
            if "first_s" in edit:
                body.append([f"progressive edit ({edit['size']}): the estimate from every "
                             f"{edit['parts']}th beam, then the whole image",
                             f"{edit['first_s'] * 1e3:.0f} ms to the estimate, "
                             f"{edit['progressive_s'] * 1e3:.0f} ms to the whole image",
                             "< 50 ms to a first image"])
        second = [x for x in startup if "second" in x["process"]]
        if second:
            body.append([f"start-up: a warm second process to its first image "
                         f"({'x'.join(map(str, plan.startup_size[:2]))}, "
                         f"{plan.startup_size[2]} beams)",
                         f"{second[0]['wall_s']:.2f} s wall", "< 1 s"])
        out += table(["what", "measured", "target"], body)
    if accuracy:
        out += ["", f"Filtered-reference error with the automatic radius (spot in fog, "
                f"{accuracy[0]['size']}, {accuracy[0]['filter']} filter, against "
                f"benchmarks/accuracy.py's float64 quadrature filtered the same way):", ""]
        out += table(["beams", "automatic radius (median)", "rel L2", "s (beams + render)"],
                     [[_count(a["count"]), f"{a['radius']:.4g}", f"{a['error']:.3%}",
                       f"{a['seconds']:.2f}"] for a in accuracy])
    if ablations:
        out += ["", f"What each render pass buys (spot scene, {ablations[0]['size']}; "
                "ratio: kernel time / the same shader's with all passes):", ""]
        out += table(["shader", "passes", "kernel ms", "total ms", "kernel ratio"],
                     [[a["shader"], a["variant"], f"{a['kernel_s'] * 1e3:.0f}",
                       f"{a['total_s'] * 1e3:.0f}", f"{a['kernel_ratio']:.2f}x"]
                      for a in ablations])
    out += ["", "Cold compile (first render of each kernel variant, tiny scene; PoCL cache "
            "empty at the start of the run):", ""]
    out += table(["kernel", "resolution", "program build s", "first render s",
                  "second render s"],
                 [[c["kernel"], c["resolution"], f"{c['build_s']:.3f}",
                   f"{c['first_render_s']:.3f}", f"{c['warm_render_s']:.3f}"] for c in cold])
    out += ["", "Warm start-up (a new process compiles the physical shader and renders "
            "a tiny scene):", ""]
    out += table(["process", "process wall s", "import..render done s", "render s",
                  "program build s"],
                 [[s["process"], f"{s['wall_s']:.2f}", f"{s['in_process_s']:.2f}",
                   f"{s['render_s']:.3f}", f"{s['build_s']:.3f}"] for s in startup])
    out += ["", "Vector instructions in PoCL's kernel binaries (objdump -d):", ""]
    if vectors and "note" in vectors[0]:
        out.append(vectors[0]["note"])
    else:
        out += table(["kernel", "work-group", "instructions", "zmm", "ymm", "xmm",
                      "calls to builtins", "other calls", "builtins called most"],
                     [[v["kernel"], v["binary"].split(os.sep)[-2].split("-goffs")[0],
                       v["instructions"], v["zmm"], v["ymm"], v["xmm"], v["builtin_calls"],
                       v["other_calls"], v["top_calls"]] for v in vectors])
    return out


def plot(rows: list[Row], curves: dict[str, list[tuple[int, float, float]]],
         path: Path) -> None:
    """Time against error for the spot and curved scenes; time against beams for dense."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.2))
    colours = {LOW: "tab:blue", HD: "tab:red", FHD: "tab:purple", (64, 36): "tab:blue",
               (96, 54): "tab:red", (32, 18): "tab:blue"}
    for ax, name in zip(axes[:2], ("spot", "curved")):
        sel = [r for r in rows if r.config.scene == name and r.error is not None]
        for res in sorted({(r.config.width, r.config.height) for r in sel}):
            col = colours.get(res, "tab:gray")
            rs = sorted((r for r in sel if (r.config.width, r.config.height) == res),
                        key=lambda r: r.beamsl.total)
            tag = f"{res[0]}x{res[1]}"
            main = [r for r in rs if r.config.radius_scale == 1.0]
            ax.plot([r.beamsl.total for r in main], [r.error for r in main], "o-", color=col,
                    label=f"beamsl {tag}")
            for r in rs:
                lab = _count(r.config.count) + ("" if r.config.radius_scale == 1.0
                                                  else f" r x{r.config.radius_scale:g}")
                ax.annotate(lab, (r.beamsl.total, r.error), fontsize=7,
                            textcoords="offset points", xytext=(4, 3))
            other = [r for r in rs if r.config.radius_scale != 1.0]
            if other:
                ax.plot([r.beamsl.total for r in other], [r.error for r in other], "o",
                        mfc="none", color=col, label=f"beamsl {tag}, other radii")
            un = [r for r in main if r.unopt_s]
            ax.plot([r.unopt_s for r in un], [r.error for r in un], "s--", color=col,
                    alpha=0.6, label=f"(1) unoptimised {tag}")
            npy = [r for r in main if r.numpy_s]
            if npy:
                ax.plot([r.numpy_s for r in npy], [r.numpy_error for r in npy], "^:",
                        color=col, alpha=0.6, label=f"(2) NumPy {tag}")
            hc = [r for r in main if r.handc_s]
            if hc:
                ax.plot([r.handc_s for r in hc],
                        [r.handc_error for r in hc], "D-.", color=col, alpha=0.6,
                        label=f"(4) hand C {tag}")
            if name == "spot" and tag in curves:
                pts = sorted(curves[tag])
                ax.plot([p[2] for p in pts], [p[1] for p in pts], "x", color=col, alpha=0.4)
                doubling = [p for p in pts if p[0] & (p[0] - 1) == 0]
                ax.plot([p[2] for p in doubling], [p[1] for p in doubling], "x-", color=col,
                        alpha=0.4, label=f"(3) ray marcher {tag} (8, 16, ... steps)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time per frame (s)")
        ax.set_ylabel("relative L2 error")
        ax.set_title({"spot": "(a) physical spot light in fog (vs quadrature)",
                      "curved": "(b) art-directed curved beams (vs 8x curves)"}[name])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    ax = axes[2]
    dense = [r for r in rows if r.config.scene == "dense"]
    for res in sorted({(r.config.width, r.config.height) for r in dense}):
        col = colours.get(res, "tab:gray")
        rs = sorted((r for r in dense if (r.config.width, r.config.height) == res),
                    key=lambda r: r.config.count)
        n = [r.config.count for r in rs]
        tag = f"{res[0]}x{res[1]}"
        ax.plot(n, [r.beamsl.total for r in rs], "o-", color=col, label=f"beamsl {tag}")
        ax.plot(n, [r.beamsl.kernel for r in rs], "o:", color=col, alpha=0.6,
                label=f"beamsl kernel only {tag}")
        ax.plot(n, [r.unopt_s for r in rs], "s--", color=col, alpha=0.6,
                label=f"(1) unoptimised {tag}")
        ax.plot(n, [r.handc_s for r in rs], "D-.", color=col, alpha=0.6,
                label=f"(4) hand C {tag}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("beams")
    ax.set_ylabel("time per frame (s)")
    ax.set_title("(c) dense thin beams")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def machine_line() -> str:
    """CPU, core count, Python and NumPy versions."""
    import platform
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (f"Machine: {cpu}, {os.cpu_count()} cores; Python {platform.python_version()}, "
            f"NumPy {np.__version__}.")


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plan", choices=sorted(PLANS), default="full")
    ap.add_argument("--quick", action="store_true", help="the same as --plan quick")
    ap.add_argument("--json", type=Path, help="write the raw numbers here")
    ap.add_argument("--markdown", type=Path, help="write the report here")
    ap.add_argument("--plot", type=Path, help="write the PNG plot here")
    ap.add_argument("--pocl-cache", default="fresh",
                    help="PoCL cache folder, or 'fresh' (default: an empty temporary one, so "
                         "cold compiles are cold)")
    ap.add_argument("--only", help="run only configurations whose label contains this")
    ap.add_argument("--child-config", help=argparse.SUPPRESS)
    ap.add_argument("--startup-child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    plan = PLANS["quick" if args.quick else args.plan]
    if args.startup_child:
        startup_child(tuple(int(x) for x in args.startup_child.split(",")))  # type: ignore
        return 0
    if args.child_config:
        child = Bench(plan, lambda s: None)
        row = child.run_config(Config(**json.loads(args.child_config)))
        march = {f"{w}x{h}": [[st, e, t] for st, (e, t) in cache.items()]
                 for (w, h), cache in child.march_cache.items()}
        print(json.dumps(dict(row=row_to_dict(row), cold=child.cold, binaries=child.binaries,
                              march=march)))
        return 0

    temp = None
    if args.pocl_cache == "fresh":
        temp = tempfile.TemporaryDirectory(prefix="beamsl-bench-pocl-")
        os.environ["POCL_CACHE_DIR"] = temp.name
    else:
        os.environ["POCL_CACHE_DIR"] = str(Path(args.pocl_cache).resolve())
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    bench = Bench(plan, log)
    rows: list[Row] = []
    started = time.perf_counter()
    configs = [c for c in plan.configs if not args.only or args.only in c.label]
    failed: list[str] = []
    for cfg in configs:
        t0 = time.perf_counter()
        try:
            if plan.isolate or cfg.scene == "dense":
                row = run_child_config(cfg, plan, bench)
            else:
                row = bench.run_config(cfg)
        except (RuntimeError, beamsl.BeamslError) as exc:
            first_line = next((ln for ln in str(exc).splitlines() if "rror" in ln), str(exc))
            failed.append(f"{cfg.label}: {first_line.strip()[:200]}")
            log(f"{cfg.label}: FAILED ({first_line.strip()[:200]})")
            continue
        rows.append(row)
        log(f"{cfg.label}: beamsl {row.beamsl.total:.3f} s, error {_err(row.error)} "
            f"[{time.perf_counter() - t0:.1f} s]")
    startup = warm_startup(plan.startup_size)
    ablations = ablation(plan.ablation_size) if not args.only else []
    edit = edit_loop(plan.edit_size, plan.edit_repeats) if not args.only else None
    accuracy: list[dict[str, Any]] = []
    if not args.only:
        size, samples, counts = plan.accuracy
        try:
            accuracy = auto_radius_accuracy(size, samples, counts)
        except (ImportError, AttributeError, TypeError, beamsl.BeamslError) as exc:
            failed.append(f"automatic-radius accuracy: {type(exc).__name__}: {exc}"[:200])
    for (w, h), cache in bench.march_cache.items():
        bench.march_curves[f"{w}x{h}"] = [(s, e, t) for s, (e, t) in cache.items() if s >= 8]
    vectors = vector_report(bench.binaries)
    lines = report(plan, rows, bench.cold, startup, vectors, machine_line(), ablations, edit,
                   accuracy)
    if failed:
        lines += ["", "Failed configurations:", ""] + [f"- {f}" for f in failed]
    lines += ["", f"Whole run: {time.perf_counter() - started:.0f} s."]
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    if args.json:
        args.json.write_text(json.dumps(dict(
            plan=plan.name, rows=[row_to_dict(r) for r in rows], cold=bench.cold,
            startup=startup, vectors=vectors, march=bench.march_curves,
            ablation=ablations, edit=edit, accuracy=accuracy), indent=1))
    if args.plot:
        plot(rows, bench.march_curves, args.plot)
    if temp is not None:
        temp.cleanup()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
