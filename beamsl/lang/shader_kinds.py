"""The shader kinds: what each kind of shader may read (globals), what it writes (outputs,
with their defaults), how its outputs combine into its result, and what runs it.

A kind is one entry of ``SHADER_KINDS``, read by the parser (its keyword), the checker,
the optimiser, the interpreter, the kernel template, ``beamslc info`` and ``--debugnan``;
the second kind, ``generator`` (run once per particle to make beams), and the third,
``beamlight`` (run once per beam sample to light surfaces), are entries like the first, not
changes to those stages.
"""
from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field

from .types import Rate, Type


@dataclass(frozen=True)
class GlobalVar:
    name: str
    type: Type
    rate: Rate
    help: str


@dataclass(frozen=True)
class OutputVar:
    name: str
    type: Type
    help: str
    # stdlib function (of no arguments) giving the physically-based value the
    # output takes when the shader does not define it; None: starts at zero.
    default_fn: str | None


@dataclass(frozen=True)
class ShaderKind:
    """One kind of shader.  Its result is the product of the ``factors`` outputs, in that
    order, unless the body writes the ``override`` output: then that output alone."""

    name: str  # the keyword declaring a shader of this kind: ``shader NAME(...) { }``
    globals: tuple[GlobalVar, ...]
    outputs: tuple[OutputVar, ...]
    # what runs it: "render", the render kernel (once per pixel x beam sample, the result
    # summed into the pixel; compiler/opencl_kernel.py) and the interpreter renderer;
    # "generate", the generator kernel (once per particle, its outputs one beam or chain
    # vertex; compiler/generator_kernel.py) and the interpreter generator; "points", the
    # interpreter over the point samples of beams that light surfaces (shading/pbgi.py)
    runner: str = "render"
    # what a shader of the kind does and where a scene file takes it (for messages)
    role: str = "renders beams"
    scene_key: str = "'shader'"
    # what ``attribute`` parameters are: "read", per-beam values the shader reads from the
    # beams; "write", per-beam values the shader computes (its default: the declared one),
    # which become the beams' attributes of that name for the render shader to read
    attributes: str = "read"
    factors: tuple[str, ...] = field(default=())
    override: str | None = None
    prelude: tuple[str, ...] = field(default=())  # stdlib files always included
    # outputs only ever multiplied together, and the stdlib function giving the product of
    # their defaults in one (the optimiser's "fuse" pass, for the render kernel only)
    fused_defaults: tuple[tuple[tuple[str, ...], str], ...] = field(default=())

    def overridden(self, written: Collection[str]) -> bool:
        """Whether a body writing the outputs ``written`` replaces the factors' product (so
        the other outputs keep no default)."""
        return self.override is not None and self.override in written

    def result_outputs(self, written: Collection[str]) -> tuple[str, ...]:
        """The outputs whose product, in order, is the result of a body writing ``written``."""
        if self.override is not None and self.override in written:
            return (self.override,)
        return self.factors

    def output_named(self, name: str) -> OutputVar | None:
        for o in self.outputs:
            if o.name == name:
                return o
        return None


S, B, C = Rate.SAMPLE, Rate.BEAM, Rate.SCENE
F, I, COL, VEC = Type.FLOAT, Type.INT, Type.COLOR, Type.VECTOR

# the scene's time and medium, which every kind reads
SCENE_GLOBALS: tuple[GlobalVar, ...] = (
    GlobalVar("time", F, C, "scene time in seconds"),
    GlobalVar("frame", F, C, "scene frame number"),
    GlobalVar("sigma_s", COL, C, "medium scattering coefficient"),
    GlobalVar("sigma_a", COL, C, "medium absorption coefficient"),
    GlobalVar("sigma_t", COL, C, "medium extinction coefficient, sigma_s + sigma_a"),
)

# what a beam carries, for the kinds that run on beams (curved beams: the segment's)
PER_BEAM_GLOBALS: tuple[GlobalVar, ...] = (
    GlobalVar("beamID", I, B, "the beam's integer id"),
    GlobalVar("power", COL, B, "the beam's RGB power Phi_p (curved beams: the segment's)"),
    GlobalVar("radius", F, B, "the beam's radius r (curved beams: the segment's)"),
    GlobalVar("length", F, B, "the beam's length (whole path for curved beams)"),
    GlobalVar("beam_dir", VEC, B, "unit direction of the beam (segment) at the sample"),
    GlobalVar("beam_start", VEC, B, "world position of the beam's start"),
)

PHASE_GLOBALS: tuple[GlobalVar, ...] = (
    GlobalVar("phase_model", I, C, "medium phase function: PHASE_ISOTROPIC, PHASE_HG, ..."),
    GlobalVar("phase_g", F, C, "medium phase function asymmetry (g or k)"),
)

BEAM_GLOBALS: tuple[GlobalVar, ...] = (
    GlobalVar("u", F, S, "distance from the sample to the beam axis (0 .. radius)"),
    GlobalVar("v", F, S, "distance along the beam from its start (arc length on curved beams)"),
    GlobalVar("z", F, S, "distance along the camera ray from the eye to the sample"),
    GlobalVar("theta", F, S, "scattering angle between beam direction and direction to the eye, 0..PI"),
    GlobalVar("cos_theta", F, S, "cos(theta)"),
    GlobalVar("sin_theta", F, S, "sin(theta), >= 0"),
    GlobalVar("inv_sin_theta", F, S,
              "1/sin(theta) of Equation 3; where the beam's chord is clipped (beam ends, eye "
              "inside, near-parallel) the exact chord integral of the kernel over k(u)"),
    GlobalVar("chord", F, S,
              "half the clipped chord's effective length (0 where Equation 3 applies as is)"),
    GlobalVar("medium_entry", F, S,
              "distance along the camera ray from the eye to where it enters the medium's "
              "box (0 when the eye is inside it or the medium is everywhere)"),
    GlobalVar("P", VEC, S, "world position of the sample"),
    GlobalVar("I", VEC, S, "unit direction of the camera ray (eye towards the sample)"),
    *PER_BEAM_GLOBALS,
    *SCENE_GLOBALS,
    *PHASE_GLOBALS,
    GlobalVar("kernel_model", I, C, "beam kernel: KERNEL_BOX or KERNEL_EPANECHNIKOV"),
)

BEAM_OUTPUTS: tuple[OutputVar, ...] = (
    OutputVar("ft", COL, "thickness term ft(u)", "physical_ft"),
    OutputVar("fb", COL, "attenuation along the beam fb(v)", "physical_fb"),
    OutputVar("fe", COL, "attenuation towards the eye fe(z)", "physical_fe"),
    OutputVar("ff", COL, "view-dependent scattering ff(theta)", "physical_ff"),
    OutputVar("radiance", COL,
              "the whole per-beam contribution; when written, replaces ft*fb*fe*ff", None),
)

PARTICLE_GLOBALS: tuple[GlobalVar, ...] = (
    GlobalVar("particle", I, S, "the particle's index, 0 .. count-1 (its beam's beamID)"),
    GlobalVar("vertex", I, S, "the vertex's index along the particle's chain, 0 .. vertices-1 "
              "(0 for straight beams)"),
    GlobalVar("P", VEC, S, "the emitter's position for the particle"),
    GlobalVar("N", VEC, S, "the emitter's unit direction there: surface normal, curve "
              "tangent, or the point's normal ((0, 0, 1) when it has none)"),
    GlobalVar("s", F, S, "curves: arc-length fraction along the curve, 0..1; otherwise "
              "particle / (count - 1)"),
    GlobalVar("element", I, S, "the index of the emitter's curve, triangle or point"),
    GlobalVar("width", F, S, "the emitter file's width there (0 where it gives none)"),
    GlobalVar("Cd", COL, S, "the emitter file's colour there (1 where it gives none)"),
    GlobalVar("count", I, C, "number of particles"),
    GlobalVar("vertices", I, C, "vertices per chain (1: each particle is a straight beam)"),
    GlobalVar("seed", I, C, "the generator's seed"),
    *SCENE_GLOBALS,
)

PARTICLE_OUTPUTS: tuple[OutputVar, ...] = (
    OutputVar("start", VEC, "the beam's start (chains: the vertex's position)", "gen_start"),
    OutputVar("dir", VEC, "the beam's direction (normalised; straight beams only)", "gen_dir"),
    OutputVar("length", F, "the beam's length (straight beams only)", "gen_length"),
    OutputVar("radius", F, "the beam's radius (chains: at the vertex)", "gen_radius"),
    OutputVar("power", COL, "the beam's RGB power (chains: at the vertex)", "gen_power"),
    OutputVar("drop", Type.BOOL, "true: no beam for this particle (chains: the chain ends "
              "before this vertex)", None),
)

POINT_GLOBALS: tuple[GlobalVar, ...] = (
    GlobalVar("P", VEC, S, "world position of the sample, a point light on the beam's axis"),
    GlobalVar("v", F, S, "distance along the beam from its start to the start of the "
              "sample's interval (arc length on curved beams)"),
    GlobalVar("dv", F, S, "length of the interval of the beam the sample stands for"),
    *PER_BEAM_GLOBALS,
    *SCENE_GLOBALS,
    *PHASE_GLOBALS,
)

POINT_OUTPUTS: tuple[OutputVar, ...] = (
    OutputVar("emit", COL, "the RGB power the sample sends to surfaces, spread over "
              "directions by the medium's phase function", "light_emit"),
)

SHADER_KINDS: dict[str, ShaderKind] = {
    "shader": ShaderKind("shader", BEAM_GLOBALS, BEAM_OUTPUTS, runner="render",
                         factors=("ft", "fb", "fe", "ff"), override="radiance",
                         prelude=("physical.bsl",),
                         fused_defaults=((("fb", "fe"), "physical_transmittance"),)),
    "generator": ShaderKind("generator", PARTICLE_GLOBALS, PARTICLE_OUTPUTS, runner="generate",
                            attributes="write", prelude=("generator.bsl",),
                            role="makes beams",
                            scene_key="'beams' as {\"generator\": \"shader\", \"shader\": ...}"),
    "beamlight": ShaderKind("beamlight", POINT_GLOBALS, POINT_OUTPUTS, runner="points",
                            prelude=("beamlight.bsl",), role="lights surfaces from beams",
                            scene_key="'surfaces.beam_light.shader'"),
}

# Named integer constants every shader may use (enumerations of scene choices).
BUILTIN_CONSTANTS: dict[str, tuple[Type, object]] = {
    "PI": (F, 3.141592653589793),
    "TWO_PI": (F, 6.283185307179586),
    "HALF_PI": (F, 1.5707963267948966),
    "INV_PI": (F, 0.3183098861837907),
    "E": (F, 2.718281828459045),
    "PHASE_ISOTROPIC": (I, 0),
    "PHASE_HG": (I, 1),
    "PHASE_SCHLICK": (I, 2),
    "PHASE_RAYLEIGH": (I, 3),
    "KERNEL_BOX": (I, 0),
    "KERNEL_EPANECHNIKOV": (I, 1),
}

PHASE_MODELS = {"isotropic": 0, "hg": 1, "henyey-greenstein": 1, "schlick": 2, "rayleigh": 3}
KERNEL_MODELS = {"box": 0, "epanechnikov": 1}
