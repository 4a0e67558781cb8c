"""``beamslc``: check, inspect, compile and render beam shaders.

Exit status: 0 success, 1 errors in the input (diagnostics printed), 2 bad usage.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from .base.diagnostics import BeamslError, CompileError, diagnostics_json, format_diagnostic
from .base.inputs import UNCONFINED, FileAccess


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("-I", dest="include", action="append", default=[], metavar="DIR",
                   help="add DIR to the #include search path")
    p.add_argument("-D", dest="defines", action="append", default=[], metavar="NAME[=VAL]",
                   help="define a preprocessor macro")
    p.add_argument("-W", dest="warnings", action="append", default=[], metavar="OPT",
                   help="as gcc: -Wall reports every warning (the default), -Wno-CODE "
                        "silences warning CODE (e.g. -Wno-W001)")
    p.add_argument("-w", dest="no_warnings", action="store_true", help="silence all warnings")
    p.add_argument("-Werror", dest="werror", action="store_true", help="treat warnings as errors")
    p.add_argument("--confine", action="store_true",
                   help="read only files under the scene's folder (check/info/compile: the "
                        "shader's folder and -I folders) and the stdlib; absolute paths, "
                        "'..' and symbolic links leading outside are refused, and a refused "
                        "file is never opened")


def _silenced(args: argparse.Namespace) -> list[str]:
    """The warning codes that -w / -Wno-CODE silence (gcc's meaning of the -W flags)."""
    if args.no_warnings:
        return ["ALL"]
    out = []
    for opt in args.warnings:
        low = opt.lower()
        if low == "all":
            continue
        if low.startswith("no-") and len(opt) > 3:
            out.append(opt[3:].upper())
        else:
            raise UsageError(f"unknown warning option '-W{opt}' (use -Wall, -Wno-CODE, -w "
                             f"or -Werror)")
    return out


class UsageError(Exception):
    """Bad command-line usage: exit status 2, as argparse's own errors."""


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="beamslc", description="The beamsl shading-language "
                                 "compiler and photon-beam renderer.")
    ap.add_argument("--version", action="version", version="beamslc 0.1.0")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("check", help="parse and type-check shaders")
    p.add_argument("files", nargs="+", metavar="FILE.bsl")
    p.add_argument("--json", action="store_true", help="print diagnostics as JSON")
    _common(p)

    p = sub.add_parser("info", help="list a shader's parameters, attributes, textures, builtins")
    p.add_argument("file", metavar="FILE.bsl")
    p.add_argument("--json", action="store_true", help="print as JSON")
    _common(p)

    p = sub.add_parser("compile", help="compile a shader to OpenCL C")
    p.add_argument("file", metavar="FILE.bsl")
    p.add_argument("-o", dest="output", metavar="OUT.cl", help="write here (default: stdout)")
    p.add_argument("-E", "--emit", default="cl", choices=["ast", "ir", "opt-ir", "cl"],
                   help="what to print: parsed AST, typed IR, optimised IR or OpenCL C")
    p.add_argument("--scene", metavar="SCENE.json", help="specialise for this scene's values")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument("-O0", dest="opt0", action="store_true", help="no specialisation")
    p.add_argument("--lanes", type=int, default=16, choices=[1, 4, 8, 16])
    _common(p)

    p = sub.add_parser("render", help="render a scene file to an image")
    p.add_argument("scene", metavar="SCENE.json")
    p.add_argument("-o", dest="output", metavar="OUT.exr",
                   help="image to write (.exr linear; .png/.jpg/.tif sRGB)")
    p.add_argument("--shader", metavar="FILE.bsl", help="use this shader instead of the scene's")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a shader parameter (repeatable)")
    p.add_argument("--size", metavar="WxH", type=_size, help="override the resolution")
    p.add_argument("--backend", default="opencl", choices=["opencl", "interp"])
    p.add_argument("--device", metavar="P[:D]|NAME",
                   help="OpenCL device (default: $BEAMSL_DEVICE or the first)")
    p.add_argument("--lanes", type=int, choices=[1, 4, 8, 16])
    p.add_argument("--time", type=_finite, help="scene time in seconds (the 'time' global)")
    p.add_argument("--frame", type=_finite, help="frame number (the 'frame' global)")
    p.add_argument("--no-binning", action="store_true", help="no screen-space culling: test every beam at every pixel")
    p.add_argument("-O0", dest="opt0", action="store_true", help="no specialisation")
    p.add_argument("--cull", type=_tolerance, metavar="TOL",
                   help="skip the least contributing beams while together they provably "
                        "add at most TOL to any pixel (physically-based shaders only); "
                        "the count and the bound are printed")
    p.add_argument("--half", dest="dtype", action="store_const", const="half", default="half",
                   help="EXR pixels as half floats (default)")
    p.add_argument("--float", dest="dtype", action="store_const", const="float",
                   help="EXR pixels as 32-bit floats")
    p.add_argument("--debugnan", action="store_true",
                   help="report the first pixel and beam that produce NaN or Inf")
    p.add_argument("--frames", metavar="RANGE",
                   help="render a sequence of frames: 1-240, 1-240x2 (every 2nd), 10, "
                        "1-10,20,30-40x5, -5--1; -o then needs one frame number "
                        "(out.####.exr, out.%%04d.exr, out.$F4.exr); see docs/sequences.md")
    p.add_argument("--fps", type=_positive, metavar="FPS",
                   help="with --frames: frames per second, each frame's time is "
                        "frame / FPS (default 24)")
    p.add_argument("--resume", action="store_true",
                   help="with --frames: skip the frames whose image is already complete")
    p.add_argument("--layers", type=_layers, metavar="LIST",
                   help="EXR layers beside the beauty: all, or a comma list of beams, "
                        "surfaces, direct, indirect, Z, transmittance, groups (one per light "
                        "group; as "
                        "beams.R/G/B ...; PNG and JPEG get the beauty only); see "
                        "docs/layers.md")
    p.add_argument("--cluster", metavar="SPEC",
                   help="with --frames: render the frames as tasks on a Dask cluster: "
                        "local (2 worker processes), local:N, or tcp://HOST:PORT (a running "
                        "scheduler; paths must be the same on its workers); see docs/farm.md")
    p.add_argument("--tiles", metavar="N|CxR",
                   help="with --frames: render each frame as N image tiles (or C columns x "
                        "R rows) on the cluster (--cluster, default local), assembled "
                        "bit-identical to a whole render")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    _common(p)

    p = sub.add_parser("deduce", help="the medium (and beam power) that give a beam two "
                       "target colours (the paper's Section 5; docs/art-direction.md)")
    p.add_argument("--c1", type=_color, required=True, metavar="R,G,B",
                   help="the beam's colour at its start (r,g,b or one grey number)")
    p.add_argument("--c2", type=_color, required=True, metavar="R,G,B",
                   help="its colour at --distance along it (darker than --c1)")
    p.add_argument("--distance", type=_positive, default=1.0, metavar="D",
                   help="the canonical distance of --c2 along the beam (default 1)")
    p.add_argument("--eye-distance", type=_tolerance, default=0.0, metavar="Z",
                   help="the distance from the eye at which the beam, seen side-on, has "
                        "these colours (default 0)")
    fixed = p.add_mutually_exclusive_group(required=True)
    fixed.add_argument("--power", type=_color, metavar="R,G,B",
                       help="the beams' power, fixed (Equation 6)")
    fixed.add_argument("--albedo", type=_color, metavar="R,G,B",
                       help="the albedo sigma_s / sigma_t, fixed; the power is deduced "
                            "(Equation 7)")
    p.add_argument("--nearest", action="store_true",
                   help="for colours no physical medium gives, the nearest that one does, "
                        "and what changed, instead of an error")
    p.add_argument("--json", action="store_true", help="print as JSON")

    p = sub.add_parser("serve", help="a live preview page: sliders, the shader in an "
                       "editor, images as you edit (docs/serve.md)")
    p.add_argument("scene", metavar="SCENE.json")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=0, help="port (default 0: a free one)")
    p.add_argument("--size", metavar="WxH", type=_size, help="render at this resolution")
    p.add_argument("--no-open", action="store_true", help="do not open a browser")
    return ap


def _layers(text: str) -> tuple[str, ...]:
    from .io.scene import LAYERS
    names = LAYERS if text.strip() == "all" else tuple(
        x.strip() for x in text.split(",") if x.strip())
    bad = [x for x in names if x not in LAYERS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown layer {bad[0]!r}" if bad else "no layer "
                                         f"named; choose from all, {', '.join(LAYERS)}")
    return tuple(dict.fromkeys(names))


def _color(text: str) -> tuple[float, ...]:
    """``r,g,b`` or one grey number; every channel finite (deduce checks the rest)."""
    parts = [x.strip() for x in text.split(",")]
    if len(parts) not in (1, 3):
        raise argparse.ArgumentTypeError(f"needs r,g,b or one number, got '{text}'")
    out = []
    for ch, x in zip("rgb", parts):
        try:
            v = float(x)
        except ValueError:
            raise argparse.ArgumentTypeError(f"needs r,g,b or one number, got '{text}'"
                                             ) from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"channel {ch} is not a finite number: "
                                             f"'{text}'")
        out.append(v)
    return tuple(out)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"needs WxH, got '{text}'") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"needs positive integers, got '{text}'")
    return w, h


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"needs a number, got '{text}'") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"needs a finite number, got '{text}'")
    return v


def _positive(text: str) -> float:
    v = _finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"needs a number > 0, got '{text}'")
    return v


def _tolerance(text: str) -> float:
    v = _finite(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"needs a number >= 0, got '{text}'")
    return v


def _defines(items: Sequence[str]) -> dict[str, str]:
    out = {}
    for d in items:
        name, _, val = d.partition("=")
        out[name] = val if val else "1"
    return out


def _params(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        name, eq, val = item.partition("=")
        if not eq or not name:
            raise BeamslError(f"--param needs NAME=VALUE, got '{item}'")
        v: Any = val
        try:
            v = json.loads(val)
        except ValueError:
            pass
        out[name] = v
    return out


def _access(args: argparse.Namespace, anchor: str) -> FileAccess:
    """``--confine``: the folder of the file named on the command line, -I folders, stdlib."""
    if not args.confine:
        return UNCONFINED
    return FileAccess.confined_to(Path(anchor).parent, *args.include)


def _compile(args: argparse.Namespace, path: str):
    from .compiler.shader import compile as bsl_compile
    return bsl_compile(Path(path), defines=_defines(args.defines), include=args.include,
                       disabled_warnings=_silenced(args), werror=args.werror,
                       access=_access(args, path))


def _print_diags(diags, sources, as_json: bool) -> None:
    if as_json:
        print(diagnostics_json(diags))
        return
    for d in diags:
        print(format_diagnostic(d, sources), file=sys.stderr)


def cmd_check(args: argparse.Namespace) -> int:
    status = 0
    all_diags = []
    for f in args.files:
        try:
            sh = _compile(args, f)
            all_diags += sh.diagnostics
            if not args.json:
                _print_diags(sh.diagnostics, sh.sources, False)
        except CompileError as exc:
            status = 1
            all_diags += exc.diagnostics
            if not args.json:
                _print_diags(exc.diagnostics, exc.sources, False)
    if args.json:
        print(diagnostics_json(all_diags))
    return status


def cmd_info(args: argparse.Namespace) -> int:
    sh = _compile(args, args.file)
    _print_diags(sh.diagnostics, sh.sources, False)
    info = sh.info()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"{info['kind']} {info['name']} ({info['file']})")
    for title, items in (("parameters", info["parameters"]), ("attributes", info["attributes"])):
        print(f"  {title}:" + ("" if items else " none"))
        for p in items:
            flags = " interactive" if p["interactive"] else ""
            meta = {k: v for k, v in p["metadata"].items() if k != "interactive"}
            print(f"    {p['type']} {p['name']} = {p['default']!r}{flags}"
                  + (f"  {meta}" if meta else ""))
    kept = ("physically-based", info["outputs_physical"]) if "outputs_physical" in info \
        else ("default", info["outputs_default"])
    print(f"  defines: {', '.join(info['outputs_defined']) or 'nothing'}"
          f"; {kept[0]}: {', '.join(kept[1]) or 'nothing'}")
    textures = info["textures"] + [f"parameter {p}" for p in info["texture_params"]]
    print(f"  textures: {', '.join(textures) or 'none'}")
    print(f"  builtins: {', '.join(info['builtins']) or 'none'}")
    print(f"  globals: {', '.join(info['globals']) or 'none'}")
    return 0


def cmd_compile(args: argparse.Namespace) -> int:
    from .compiler.optimise import PASSES
    from .lang.printer import body_text, program_text
    from .renderer.bind import RenderOptions, render_passes, resolve_params, specialisation
    sh = _compile(args, args.file)
    _print_diags(sh.diagnostics, sh.sources, False)
    generator = sh.result.kind.runner == "generate"
    if generator and args.scene:
        raise BeamslError("--scene gives a render shader's parameters; a generator's come "
                          "from --param", args.file)
    spec = None
    passes = PASSES
    if not args.opt0:  # what the renderer would build (for any scene, without one)
        values: dict[str, Any] = {}
        medium, options = None, RenderOptions()
        if args.scene:
            from .io.scene import load_scene
            sc = load_scene(args.scene, {"shader": args.file}, access=_access(args, args.scene))
            values = resolve_params(sh, {**sc.params, **_params(args.param)})
            medium, options = sc.medium, sc.options
        elif args.param:
            try:
                values = resolve_params(sh, _params(args.param))
            except BeamslError as exc:
                raise BeamslError(f"{exc.message} (from --param)", args.file) from None
        spec = specialisation(sh, values, medium, options)
        passes = PASSES if generator else render_passes(options)
    if args.emit == "ast":
        text = program_text(sh.program, typed=False)
    elif args.emit == "ir":
        text = program_text(sh.program, typed=True)
    elif args.emit == "opt-ir":
        text = body_text(sh.optimised_body(spec, passes))
    elif generator:
        text = sh.generator_kernel(spec, passes).source
    elif sh.result.kind.runner != "render":
        raise BeamslError(f"'{sh.name}' is a {sh.result.kind.name}, which runs in the float64 "
                          "interpreter and has no kernel: -E ast, ir or opt-ir show it",
                          args.file)
    else:
        text = sh.kernel(spec, lanes=args.lanes, passes=passes).source
    if args.output:
        from .base.atomic import atomic_write_text
        atomic_write_text(args.output, text)
    else:
        sys.stdout.write(text)
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from .base.images import write_image
    from .io.scene import load_scene
    from .io.sequence import image_metadata
    if args.frames is None:
        for flag, given in (("--fps", args.fps is not None), ("--resume", args.resume),
                            ("--cluster", args.cluster is not None),
                            ("--tiles", args.tiles is not None)):
            if given:
                raise BeamslError(f"{flag} applies to sequences: give --frames too")
    else:
        for flag, value in (("--time", args.time), ("--frame", args.frame)):
            if value is not None:
                raise BeamslError(f"{flag} cannot be used with --frames: each frame's "
                                  f"'frame' is its number and its 'time' frame / fps "
                                  f"(--fps)")
    ov: dict[str, Any] = {"params": _params(args.param), "render": {}, "origin": {
        "params": "--param", "defines": "-D", "size": "--size", "shader": "--shader",
        "render.lanes": "--lanes", "render.cull_tolerance": "--cull", "render.time": "--time",
        "render.frame": "--frame", "render.binning": "--no-binning", "render.specialise": "-O0"}}
    if args.shader:
        ov["shader"] = args.shader
    if args.defines:
        ov["defines"] = _defines(args.defines)
    if args.size:
        ov["size"] = args.size
    for k, v in (("lanes", args.lanes), ("cull_tolerance", args.cull), ("time", args.time),
                 ("frame", args.frame)):
        if v is not None:
            ov["render"][k] = v
    if args.no_binning:
        ov["render"]["binning"] = False
    if args.opt0:
        ov["render"]["specialise"] = False
    if args.frames is not None:
        return _render_frames(args, ov)
    scene = load_scene(args.scene, ov, access=_access(args, args.scene))
    _print_diags(scene.shader.diagnostics, scene.shader.sources, False)
    output = args.output or scene.output
    if not output:
        raise BeamslError("no output image: give -o OUT.exr" + (
            " (with --confine the scene's 'output' is not used)" if args.confine
            else " or 'output' in the scene"), args.scene)
    _check_output(output)
    _warn_cull(args, scene)
    t0 = time.perf_counter()
    res = scene.render(args.backend, layers=args.layers or (), progress=not args.quiet,
                       debug_nan=args.debugnan, device=args.device)
    img = res.image
    if args.debugnan:
        import numpy as np
        if not np.all(np.isfinite(img)):
            print(f"{args.scene}: error: {_explain_nan(scene, res, args)}", file=sys.stderr)
            return 1
    meta = image_metadata(scene, res, args.backend, time.perf_counter() - t0)
    write_image(output, img, meta, dtype=args.dtype, layers=res.layers)
    if not args.quiet and args.cull is not None and not scene.shader.decl.outputs_written:
        print(f"culled {res.stats.get('culled', 0)} of {res.stats.get('segments', 0)} "
              f"segments; added error <= {res.stats.get('cull_error_bound', 0.0):.3g} per "
              f"pixel (tolerance {args.cull:g})", file=sys.stderr)
    if not args.quiet:
        print(f"wrote {output} ({img.shape[1]}x{img.shape[0]}, {len(scene.beams)} beams, "
              f"{time.perf_counter() - t0:.2f}s)", file=sys.stderr)
    return 0


def _warn_cull(args: argparse.Namespace, scene: Any) -> None:
    if args.cull is not None and scene.shader.decl.outputs_written and not args.quiet:
        print(f"{args.scene}: warning: --cull has no effect: shader '{scene.shader.name}' "
              f"defines {', '.join(sorted(scene.shader.decl.outputs_written))}, so no bound "
              f"on a beam's contribution is known", file=sys.stderr)


def _render_frames(args: argparse.Namespace, ov: dict[str, Any]) -> int:
    """``render --frames``: the sequence loop of beamsl.io.sequence, with the single
    render's reports (the shader's warnings and --cull's once, --debugnan's explanation)."""
    from .io.sequence import DEFAULT_FPS, check_pattern, parse_frames, render_sequence
    frames = parse_frames(args.frames)
    if args.cluster is not None or args.tiles is not None:
        from .io.farm import parse_cluster, parse_tiles
        cluster = "local" if args.cluster is None else args.cluster
        parse_cluster(cluster)
        if args.tiles is not None:
            parse_tiles(args.tiles)
        if args.debugnan:
            raise BeamslError("--debugnan cannot be used with --cluster or --tiles: render "
                              "the frame alone to explain its NaNs")
    if args.output:
        check_pattern(args.output, what="-o")
    elif args.confine:
        raise BeamslError("no output images: give -o OUT.####.exr (with --confine the "
                          "scene's 'output' is not used)", args.scene)
    if args.cluster is not None or args.tiles is not None:
        from .io.farm import render_frames
        render_frames(args.scene, frames, args.output, cluster=cluster, tiles=args.tiles,
                      fps=DEFAULT_FPS if args.fps is None else args.fps, resume=args.resume,
                      overrides=ov, access=_access(args, args.scene), backend=args.backend,
                      dtype=args.dtype,
                      render_options={"device": args.device, "layers": args.layers or ()},
                      frames_text=args.frames.strip(), quiet=args.quiet)
        return 0
    loaded = []

    def on_scene(frame: int, scene: Any) -> None:
        if loaded:
            return
        loaded.append(frame)
        _print_diags(scene.shader.diagnostics, scene.shader.sources, False)
        _warn_cull(args, scene)

    def on_render(frame: int, scene: Any, res: Any) -> None:
        if args.debugnan:
            import numpy as np
            if not np.all(np.isfinite(res.image)):
                raise BeamslError(_explain_nan(scene, res, args), args.scene)

    render_sequence(args.scene, frames, args.output,
                    fps=DEFAULT_FPS if args.fps is None else args.fps, resume=args.resume,
                    overrides=ov, access=_access(args, args.scene), backend=args.backend,
                    dtype=args.dtype,
                    render_options={"debug_nan": args.debugnan, "device": args.device,
                                    "layers": args.layers or ()},
                    frames_text=args.frames.strip(), quiet=args.quiet, on_scene=on_scene,
                    on_render=on_render)
    return 0


def _check_output(output: str) -> None:
    """Refuse an output the render could not write, before spending the render on it."""
    from .base.images import image_format
    image_format(output)
    folder = Path(output).parent
    if not folder.is_dir():
        raise BeamslError(f"output folder '{folder}' does not exist", output)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise BeamslError(f"output folder '{folder}' is not writable", output)


def _explain_nan(scene: Any, res: Any, args: argparse.Namespace) -> str:
    """The --debugnan message: pixel, beam and first shader line (beamsl.renderer.debugnan)."""
    import numpy as np
    if args.backend == "opencl" and "nan_pixel" in res.stats:
        from .renderer.debugnan import explain_nan
        from .renderer.bind import RenderOptions
        opts = RenderOptions(**{**vars(scene.options), "device": args.device})
        rep = explain_nan(scene.shader, scene.beams, scene.render_camera(), scene.medium,
                          scene.params, scene.textures, opts, result=res,
                          access=scene.access, base_dir=scene.base_dir)
        if rep is not None:
            return f"{rep} (shader '{scene.shader.name}')"
    y, x, _ = (int(v) for v in np.argwhere(~np.isfinite(res.image))[0])
    return f"NaN/Inf at pixel {(x, y)} (shader '{scene.shader.name}')"


def cmd_serve(args: argparse.Namespace) -> int:
    import ipaddress
    from .io.serve import Session, run_server
    if not 0 <= args.port <= 65535:
        raise BeamslError(f"--port: needs 0 (any free port) to 65535, got {args.port}")
    session = Session(args.scene, size=args.size)
    _print_diags(session.shader.diagnostics, session.shader.sources, False)
    try:
        local = ipaddress.ip_address(args.host.strip("[]")).is_loopback
    except ValueError:
        local = args.host == "localhost"
    if not local:
        print(f"beamslc serve: warning: listening on {args.host}: anyone who can reach it "
              "can edit the shader and save it", file=sys.stderr)
    run_server(session, args.host, args.port, open_browser=not args.no_open)
    return 0


def cmd_deduce(args: argparse.Namespace) -> int:
    from .renderer.deduce import CHANNELS, TargetError, deduce
    try:
        found = deduce(args.c1, args.c2, args.distance, power=args.power, albedo=args.albedo,
                       eye_distance=args.eye_distance, nearest=args.nearest)
    except TargetError as exc:
        flag = {"eye_distance": "--eye-distance"}.get(exc.target or "", f"--{exc.target}")
        msg = exc.message.replace("nearest physical answer", "nearest physical answer "
                                  "(--nearest)")
        raise BeamslError(f"{flag}: {msg}" if exc.target else msg) from None
    medium = {"sigma_s": found.sigma_s.tolist(), "sigma_a": found.sigma_a.tolist()}
    if args.json:
        print(json.dumps({**found.to_dict(), "medium": medium}, indent=2))
        return 0
    fixed = "power fixed" if found.equation == 6 else "albedo fixed, power deduced"
    print(f"Equation {found.equation} ({fixed}): C1 at the beam's start, C2 at "
          f"{found.distance:g} along it, seen side-on from {found.eye_distance:g}")
    print(f"  {'':8}" + "".join(f"{c:>13}" for c in CHANNELS))
    for name in ("sigma_s", "sigma_a", "sigma_t", "albedo", "power", "c1", "c2"):
        values = getattr(found, name)
        print(f"  {name:8}" + "".join(f"{x:13.6g}" for x in values))
    for ch, note in zip(CHANNELS, found.notes):
        if note:
            print(f"  nearest, channel {ch}: {note}")
    print('scene: "medium": ' + json.dumps({k: [round(x, 9) for x in v]
                                            for k, v in medium.items()}))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``beamslc``; returns the exit status."""
    if argv is None:  # the process's entry point, not a call from a host program
        from .base.atomic import install_signal_handlers
        install_signal_handlers()  # SIGTERM/SIGHUP unwind (temporaries go), exit 143/129
    ap = _parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(argv)
    if args.command is None:
        ap.print_help(sys.stderr)
        return 2
    try:
        if hasattr(args, "warnings"):
            _silenced(args)
    except UsageError as exc:
        ap.error(str(exc))
    handler = {"check": cmd_check, "info": cmd_info, "compile": cmd_compile,
               "render": cmd_render, "deduce": cmd_deduce, "serve": cmd_serve}[args.command]
    try:
        return handler(args)
    except CompileError as exc:
        _print_diags(exc.diagnostics, exc.sources, getattr(args, "json", False))
        return 1
    except BeamslError as exc:
        where = f"{exc.where}: " if exc.where else "beamslc: "
        print(f"{where}error: {exc.message}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("beamslc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
