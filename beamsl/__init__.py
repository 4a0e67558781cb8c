"""beamsl: a shading language and renderer for art-directable volumetric light.

    import beamsl
    shader = beamsl.compile("examples/spot_fog/physical.bsl")
    image = beamsl.render(shader, beams, camera, medium).image

Shaders are checked by the front end (``parse`` -> ``check``), specialised per scene by
``optimise``, turned into OpenCL C by ``codegen_cl``/``kernel`` and run by ``render_cl``
(or by the float64 reference interpreter, ``interp``).
"""
from __future__ import annotations

from .beams import Beams, load_beams, save_beams
from .camera import Camera
from .compiler import ParamInfo, Shader, compile
from .diagnostics import BeamslError, CompileError, Diagnostic
from .inputs import FileAccess
from .medium import Medium
from .render import RenderOptions, RenderResult, render
from .scene import Scene, load_scene

__version__ = "0.1.0"

__all__ = ["Beams", "BeamslError", "Camera", "CompileError", "Diagnostic", "FileAccess",
           "Medium", "ParamInfo", "RenderOptions", "RenderResult", "Scene", "Shader",
           "compile", "load_beams", "load_scene", "render", "save_beams"]
