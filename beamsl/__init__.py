"""beamsl: a shading language and renderer for art-directable volumetric light.

    import beamsl
    shader = beamsl.compile("examples/spot_fog/physical.bsl")
    image = beamsl.render(shader, beams, camera, medium).image

The package reads as the pipeline: ``base`` (messages, user files, images), ``lang`` (the
front end: preprocess, parse, check; the op, builtin and shader-kind tables; folding and
the float64 interpreter), ``compiler`` (analyses, optimiser passes, OpenCL code and the
kernel's source; ``compile`` -> ``Shader``), ``renderer`` (scene data, binning, binding a
shader to a scene, the OpenCL and interpreter backends), ``generation`` (making beams) and
``io`` (scene files), with the CLI (``cli``) and this public API on top.
"""
from __future__ import annotations

from .base.diagnostics import BeamslError, CompileError, Diagnostic
from .base.inputs import FileAccess
from .compiler.shader import ParamInfo, Shader, compile
from .generation.procedural import generate
from .io.farm import render_frames
from .io.scene import Scene, load_scene
from .renderer.beams import Beams, load_beams, save_beams
from .renderer.camera import Camera
from .renderer.deduce import Deduced, deduce
from .renderer.medium import Medium
from .renderer.render import RenderOptions, RenderResult, render, render_progressive

__version__ = "0.1.0"

__all__ = ["Beams", "BeamslError", "Camera", "CompileError", "Deduced", "Diagnostic",
           "FileAccess", "Medium", "ParamInfo", "RenderOptions", "RenderResult", "Scene", "Shader",
           "compile", "deduce", "generate", "load_beams", "load_scene", "render", "render_frames",
           "render_progressive", "save_beams"]
