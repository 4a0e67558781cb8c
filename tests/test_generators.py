"""Generator shaders (the second shader kind): checked like render shaders, run by the OpenCL
generator kernel and by the float64 interpreter, which must agree; chains become curved
beams; the same seed and frame give the same beams; Python callables share the defaults."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError, CompileError
from beamsl.generation.emitters import Particles
from beamsl.generation.procedural import generate, run_generator
from beamsl.lang.noise import hash3

SPARKS = """
generator sparks(float spread = 0.3, attribute float heat = 0.5, attribute color tint = 1)
{
    dir = rand_cone(N, spread, 0);
    length = 0.5 + rand(2) + 0.1 * time;
    radius = 0.01 + 0.02 * noise(P * 3.0);
    power = Cd * (1 + s);
    heat = rand(3);
    tint = color(rand(4), 0.5, element);
    if (rand(5) < 0.25)
        drop = true;
}
"""

CHAIN = """
generator smoke(float rise = 0.2, attribute float age = 2)
{
    float t = vertex / (vertices - 1.0);
    start = P + vector(0.05 * snoise(t * 4 + rand(0) * 10 + time), rise * vertex,
                       0.05 * snoise(t * 4 + rand(1) * 10));
    radius = 0.02 + 0.03 * t;
    power = color(1 - 0.5 * t, 0.8, 0.6) / vertices;
    if (vertex > 2 && vrand(7) < 0.1)
        drop = true;
    age = rand(5) + frame;
}
"""


def particles(n: int, seed: int = 1) -> Particles:
    rng = np.random.default_rng(seed)
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    return Particles(P=rng.uniform(-1, 1, (n, 3)), N=normal, s=np.linspace(0, 1, n),
                     element=(np.arange(n) // 7).astype(np.int32),
                     width=rng.uniform(0, 0.1, n), Cd=rng.uniform(0, 1, (n, 3)))


@pytest.fixture(scope="module")
def sparks() -> beamsl.Shader:
    return beamsl.compile(SPARKS, filename="sparks.bsl")


@pytest.fixture(scope="module")
def smoke() -> beamsl.Shader:
    return beamsl.compile(CHAIN, filename="smoke.bsl")


def test_kernel_matches_interpreter(sparks: beamsl.Shader) -> None:
    p = particles(4000)
    kw = dict(seed=11, time=2.5, params={"spread": 0.6})
    ref = run_generator(sparks, p, backend="interp", **kw)
    got = run_generator(sparks, p, backend="opencl", **kw)
    assert np.array_equal(ref["drop"], got["drop"])
    assert 0.2 < ref["drop"].mean() < 0.3
    for key in ("start", "dir", "length", "radius", "power", "heat", "tint"):
        err = np.abs(got[key] - ref[key]).max() / max(1.0, np.abs(ref[key]).max())
        print(f"{key}: max error {err:.2e}")
        assert err < 2e-6, key
    # rand(k) is hash(k, particle, seed), exactly, in both
    assert np.array_equal(ref["heat"], hash3(3, np.arange(4000), 11))
    d = ref["dir"]
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    cos = np.einsum("ij,ij->i", d, p.N)
    assert cos.min() >= np.cos(0.6) - 1e-12 and cos.min() < np.cos(0.6) + 0.01


def test_beams_from_a_generator(sparks: beamsl.Shader) -> None:
    p = particles(1000)
    b = generate(sparks, p, seed=3)
    out = run_generator(sparks, p, seed=3, backend="interp")
    live = np.flatnonzero(~out["drop"])
    assert len(b) == len(live)
    assert np.array_equal(b.beam_id, live)  # a beam's id is its particle's index
    assert np.allclose(b.length, out["length"][live], rtol=1e-6)
    assert np.allclose(b.attributes["heat"], out["heat"][live], rtol=1e-6)
    assert b.attributes["tint"].shape == (len(live), 3)
    assert np.allclose(b.start, p.P[live], atol=1e-6)  # start's default is P


def test_determinism_seed_and_frame(smoke: beamsl.Shader) -> None:
    p = particles(300)
    a = generate(smoke, p, vertices=12, seed=5, time=1.0, frame=24)
    b = generate(smoke, p, vertices=12, seed=5, time=1.0, frame=24)
    c = generate(smoke, p, vertices=12, seed=6, time=1.0, frame=24)
    d = generate(smoke, p, vertices=12, seed=5, time=1.5, frame=36)
    assert np.array_equal(a.curves.vertices, b.curves.vertices)
    assert np.array_equal(a.curves.offsets, b.curves.offsets)
    assert not np.array_equal(a.curves.vertices[:50], c.curves.vertices[:50])
    # time moves the beams, frame reaches the attributes
    assert not np.array_equal(a.curves.vertices[:50], d.curves.vertices[:50])
    assert np.allclose(d.curves.attributes["age"] - 12, a.curves.attributes["age"], atol=1e-5)


def test_chains_become_curved_beams(smoke: beamsl.Shader) -> None:
    p = particles(500)
    out = run_generator(smoke, p, vertices=10, seed=2, backend="interp")
    got = run_generator(smoke, p, vertices=10, seed=2, backend="opencl")
    assert np.array_equal(out["drop"], got["drop"])
    assert np.abs(out["start"] - got["start"]).max() < 2e-6
    beams = generate(smoke, p, vertices=10, seed=2)
    curves = beams.curves
    assert beams.n_straight == 0 and curves is not None
    drop = out["drop"].reshape(500, 10)
    # a chain ends before its first dropped vertex
    first_drop = np.where(drop.any(axis=1), drop.argmax(axis=1), 10)
    assert np.array_equal(np.diff(curves.offsets), first_drop[curves.beam_id])
    assert (first_drop < 10).sum() > 50  # the test sees truncated chains
    k = int(np.flatnonzero(first_drop[curves.beam_id] == 10)[0])
    pid = int(curves.beam_id[k])
    verts = curves.vertices[curves.offsets[k]:curves.offsets[k + 1]]
    assert np.allclose(verts, out["start"][pid * 10:(pid + 1) * 10], atol=1e-6)
    assert np.allclose(curves.radius[curves.offsets[k]:curves.offsets[k + 1]],
                       0.02 + 0.03 * np.arange(10) / 9, atol=1e-6)
    assert np.allclose(curves.attributes["age"][k], out["age"][pid * 10], atol=1e-6)


def test_generated_attributes_reach_the_render_shader(sparks: beamsl.Shader) -> None:
    """A generator's attribute is the beams' attribute of that name."""
    p = particles(200)
    beams = generate(sparks, p, seed=1)
    hot_shader = beamsl.compile("shader hot(attribute float heat = 0) { ft *= heat; }",
                                filename="hot.bsl")
    plain = beamsl.compile("shader plain() { }", filename="plain.bsl")
    cam = beamsl.Camera(position=(0, 0, 5), look_at=(0, 0, 0), fov=60, width=48, height=32)
    med = beamsl.Medium(sigma_s=0.2, sigma_a=0.0)
    hot = beamsl.render(hot_shader, beams, cam, med, backend="interp").image
    ones = beams.subset(np.arange(len(beams)))
    ones.attributes["heat"] = np.ones(len(beams))
    full = beamsl.render(hot_shader, ones, cam, med, backend="interp").image
    base = beamsl.render(plain, beams, cam, med, backend="interp").image
    assert np.allclose(full, base, rtol=1e-9, atol=1e-12)
    assert 0.2 * base.sum() < hot.sum() < 0.8 * base.sum()


def test_python_callable_shares_the_defaults() -> None:
    p = particles(64)

    def sideways(parts: Particles, vertex: np.ndarray, seed: int, time: float,
                 frame: float) -> dict[str, object]:
        return {"direction": np.tile([1.0, 0.0, 0.0], (len(parts), 1)), "length": 2.0,
                "drop": parts.s > 0.5, "weight": parts.s * 2}

    b = generate(sideways, p)
    keep = np.flatnonzero(p.s <= 0.5)
    assert np.array_equal(b.beam_id, keep)
    assert np.allclose(b.start, p.P[keep])  # default start: P
    assert np.allclose(b.radius, np.where(p.width > 0, 0.5 * p.width, 0.05)[keep])
    assert np.allclose(b.power, p.Cd[keep])  # default power: Cd
    assert np.allclose(b.attributes["weight"], 2 * p.s[keep])
    with pytest.raises(BeamslError, match="'length' must have shape"):
        generate(lambda parts, **kw: {"length": [1.0, 2.0]}, p)
    with pytest.raises(BeamslError, match="must return a mapping"):
        generate(lambda parts, **kw: 3, p)


@pytest.mark.parametrize("body,message", [
    ("radius = -0.1;", "particle 0: 'radius' must be > 0"),
    ("power = particle == 3 ? color(1, -1, 0) : color(1);",
     "particle 3: 'power' must be >= 0"),
    ("dir = vector(0);", "particle 0: 'dir' is zero"),
    ("float x = 1e30; length = particle == 2 ? x * x : 1.0;",
     "particle 2: 'length' is (not finite|outside the float32 range)"),
])
def test_bad_outputs_name_the_particle(body: str, message: str) -> None:
    sh = beamsl.compile(f"generator bad() {{ {body} }}", filename="bad.bsl")
    for backend in ("interp", "opencl"):
        with pytest.raises(BeamslError, match=message):
            generate(sh, particles(8), backend=backend)


def test_checker_knows_the_kinds() -> None:
    with pytest.raises(CompileError) as err:
        beamsl.compile("generator g(attribute float radius = 1) { }", filename="g.bsl")
    assert "E109" in str(err.value.diagnostics[0].code)
    with pytest.raises(CompileError) as err:
        beamsl.compile("generator g() { ft = 1; }", filename="g.bsl")
    assert "unknown name 'ft'" in err.value.diagnostics[0].message
    with pytest.raises(CompileError) as err:
        beamsl.compile("shader g() { ft = rand(1); }", filename="g.bsl")
    assert "unknown function 'rand'" in err.value.diagnostics[0].message
    render = beamsl.compile("shader r() { }", filename="r.bsl")
    with pytest.raises(BeamslError, match="not a generator"):
        run_generator(render, particles(2))


def test_cli_check_info_compile(tmp_path: Path) -> None:
    f = tmp_path / "sparks.bsl"
    f.write_text(SPARKS)
    run = lambda *a: subprocess.run([sys.executable, "-m", "beamsl.cli", *a],  # noqa: E731
                                    capture_output=True, text=True, timeout=120)
    r = run("check", str(f))
    assert r.returncode == 0, r.stderr
    r = run("info", "--json", str(f))
    info = json.loads(r.stdout)
    assert info["kind"] == "generator"
    assert [a["name"] for a in info["attributes"]] == ["heat", "tint"]
    assert info["outputs_default"] == ["start"]
    r = run("compile", "-E", "cl", str(f))
    assert r.returncode == 0 and "__kernel void bsl_generate" in r.stdout
    assert "bsl_render" not in r.stdout
    baked = run("compile", "-E", "cl", "--param", "spread=0.7", str(f)).stdout
    # the parameter is baked in: rand_cone's sin(spread / 2) folded to a constant
    assert "p_spread" not in baked and str(np.float32(np.sin(0.35))) in baked


EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize("name", ["door_crack", "torch", "figure1", "figure7"])
def test_example_generators_kernel_matches_interpreter(name: str) -> None:
    """The examples' generators, as their scenes run them, in both backends."""
    from beamsl.base.inputs import UNCONFINED
    from beamsl.generation.emitters import emitter_from_spec
    folder = EXAMPLES / name
    scene = json.loads((folder / "scene.json").read_text())
    specs = scene["beams"] if isinstance(scene["beams"], list) else [scene["beams"]]
    for spec in specs:
        shader = beamsl.compile(folder / spec["shader"])
        emitter = emitter_from_spec(spec["emitter"], folder, UNCONFINED, "emitter")
        k = spec.get("vertices", 1)
        along = spec.get("along_curves", False)
        parts = (emitter.chain_particles(k) if along else
                 emitter.emit(min(spec.get("count", len(emitter)), 400), seed=spec["seed"]))
        kw = dict(vertices=k, seed=spec["seed"], time=scene["render"]["time"],
                  frame=scene["render"]["frame"], per_vertex=along)
        ref = run_generator(shader, parts, backend="interp", **kw)
        got = run_generator(shader, parts, backend="opencl", **kw)
        assert np.array_equal(ref["drop"], got["drop"])
        for key in set(ref) - {"drop"}:
            err = np.abs(got[key] - ref[key]).max() / max(1.0, np.abs(ref[key]).max())
            assert err < 1e-5, (spec["shader"], key, err)


def test_figure1_curves_grow_with_time() -> None:
    """Figure 1's chains follow the USD curves and grow along them as time passes."""
    from beamsl.generation.emitters import CurveEmitter
    folder = EXAMPLES / "figure1"
    shader = beamsl.compile(folder / "grow.bsl")
    emitter = CurveEmitter.from_file(folder / "curves.usda")
    parts = emitter.chain_particles(64)
    lengths = []
    for t in (0.5, 2.0, 3.5, 6.0):
        b = generate(shader, parts, vertices=64, seed=4, time=t, per_vertex=True)
        lengths.append(0.0 if b.curves is None else float(b.curves.path_length().sum()))
    assert lengths[0] < lengths[1] < lengths[2] < lengths[3]
    # fully grown without wavering: the chains are the curves, resampled by arc length
    full = generate(shader, emitter.chain_particles(400), vertices=400, seed=4, time=100.0,
                    per_vertex=True, params={"waver": 0.0}, backend="interp")
    assert len(full.curves) == len(emitter)
    rel = np.abs(full.curves.path_length() - emitter.curve_length) / emitter.curve_length
    assert rel.max() < 0.02, rel.max()


def test_cli_time_reaches_the_generator(tmp_path: Path) -> None:
    """--time and --frame set the generator's time (the beams are made at load)."""
    from beamsl.cli import main
    import OpenImageIO as oiio
    sums = []
    for t in ("0.8", "3.5"):
        out = tmp_path / f"f{t}.exr"
        assert main(["render", str(EXAMPLES / "figure1" / "scene.json"), "--size", "64x36",
                     "--time", t, "-o", str(out)]) == 0
        sums.append(float(oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT).sum()))
    assert 0 < sums[0] < 0.8 * sums[1]


def test_program_cache_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every edit of a shader builds a program: a long session keeps only the latest (an
    unbounded cache ran a fuzz worker out of memory after ~1500 generator edits)."""
    from beamsl.renderer import opencl
    monkeypatch.setattr(opencl, "MAX_PROGRAMS", 3)
    ctx = opencl.get_context()
    for k in range(5):
        opencl.build_program(ctx, f"__kernel void k(__global float* x) {{ x[0] = {k}.0f; }}")
    assert len(opencl._PROGRAMS) == 3
    last = opencl.build_program(ctx, "__kernel void k(__global float* x) { x[0] = 4.0f; }")
    assert list(opencl._PROGRAMS.values())[-1] is last


def test_no_live_particle_gives_no_beams(sparks: beamsl.Shader) -> None:
    drop_all = beamsl.compile("generator none() { drop = true; radius = -1; }",
                              filename="none.bsl")
    assert len(generate(drop_all, particles(10))) == 0
    assert len(generate(drop_all, particles(10), vertices=4)) == 0
    assert len(generate(sparks, particles(0))) == 0


def test_scene_generator_beams_end_at_occluders(tmp_path: Path) -> None:
    (tmp_path / "fall.bsl").write_text("""
generator fall()
{
    vector d = normalize(vector(0, -1, 0) + 0.5 * rand_sphere(0));
    start = P + d * 0.5 * vertex;
    dir = d;
    length = 3;
    radius = 0.02;
}""")
    (tmp_path / "r.bsl").write_text("shader r() { }")
    for vertices, occluded in ((1, True), (4, True), (4, False)):
        scene = {"shader": "r.bsl", "camera": {"width": 8, "height": 6},
                 "occluders": [{"type": "plane", "point": [0, 0.5, 0], "normal": [0, 1, 0]}],
                 "beams": {"generator": "shader", "shader": "fall.bsl", "count": 300,
                           "vertices": vertices, "occluded": occluded,
                           "emitter": {"type": "points", "points": [[0, 1.5, 0]]}}}
        (tmp_path / "s.json").write_text(json.dumps(scene))
        b = beamsl.load_scene(tmp_path / "s.json").beams
        if vertices == 1:
            ends = b.start + b.direction * b.length[:, None]
            assert np.allclose(ends[:, 1], 0.5, atol=1e-9)  # every beam reaches the floor
        elif occluded:
            assert len(b.curves) == 300 and abs(b.curves.vertices[:, 1].min() - 0.5) < 1e-9
            # most chains reach the floor (their last vertex would be below it) and end on it
            ends = b.curves.vertices[b.curves.offsets[1:] - 1]
            assert (np.abs(ends[:, 1] - 0.5) < 1e-9).sum() > 200
        else:
            assert b.curves.vertices[:, 1].min() < 0.4  # through the floor


def test_a_generator_cannot_render(tmp_path: Path) -> None:
    """A generator where a render shader belongs is refused, naming where, not a
    traceback: from Python, and as a scene's 'shader'."""
    gen = beamsl.compile(SPARKS, filename="sparks.bsl")
    cam = beamsl.Camera(width=8, height=6)
    with pytest.raises(BeamslError, match="is a generator, which makes beams") as err:
        beamsl.render(gen, beamsl.Beams(), cam)
    assert err.value.where == "sparks.bsl:2:1"
    (tmp_path / "sparks.bsl").write_text(SPARKS)
    (tmp_path / "s.json").write_text(json.dumps({
        "shader": "sparks.bsl", "camera": {"width": 8, "height": 6},
        "beams": {"generator": "shader", "shader": "sparks.bsl", "count": 3,
                  "emitter": {"type": "points", "points": [[0, 0, 0]]}}}))
    with pytest.raises(BeamslError, match="s.json: shader: 'sparks'"):
        beamsl.load_scene(tmp_path / "s.json")
