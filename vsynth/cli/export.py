"""``vsynth export`` and ``vsynth render``: results to files other software reads, and to video.

Registered by :func:`vsynth.cli.make_parser`.  Heavy modules (pyvista, scipy) load only when a
command runs.
"""

from __future__ import annotations

from pathlib import Path

from vsynth.cli import signals
from vsynth.cli.common import run_job
from vsynth.errors import ParameterError, VSynthError

__all__ = ["register"]

_FILE_SUFFIXES = {"npy": (".npy",), "gltf": (".glb", ".gltf"), "json": (".json",), "tsv": (".tsv",), "mp4": (".mp4",),
                  "photo": (".mp4",), "arkit": (".csv", ".json"), "livelink": (".csv",),
                  "arkit-gltf": (".glb", ".gltf")}  # formats that write one file (obj/ply write a folder)
_SUFFIX_FORMAT = {".npy": "npy", ".glb": "gltf", ".gltf": "gltf", ".json": "json", ".tsv": "tsv", ".mp4": "mp4"}


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ParameterError(f"--size {text!r} must be WIDTHxHEIGHT, e.g. 640x480") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ParameterError(f"--size {text!r}: each side must be 16-8192 pixels")
    return w, h


def _format_of(a) -> str:
    from vsynth.animation.export import FORMATS

    if a.format:
        return a.format
    suffix = Path(a.output).suffix.lower()
    if suffix in _SUFFIX_FORMAT:
        return _SUFFIX_FORMAT[suffix]
    raise ParameterError(f"cannot tell the format from {a.output!r}; pass --format "
                         "{" + ",".join(FORMATS) + "}")


def _real(path, n_vertices: int):
    """``--real``: finite meshes [frames, n_vertices, 3] (or [frames, 3 * n_vertices]) from a ``.npy``."""
    import numpy as np

    from vsynth.io.read import load_npy

    p = Path(path)
    if not p.exists():
        raise VSynthError("no such file", path=p)
    a = load_npy(p, what="a .npy array of meshes")
    if a.ndim == 2 and a.shape[1] == 3 * n_vertices:
        a = a.reshape(len(a), n_vertices, 3)
    if a.ndim != 3 or a.shape[1:] != (n_vertices, 3) or not len(a) or a.dtype.kind not in "fiu":
        raise VSynthError(f"{a.dtype} array of shape {a.shape}; expected meshes [frames, {n_vertices}, 3] like "
                          "the result's", path=p)
    bad = ~np.isfinite(a).all(axis=(1, 2))
    if bad.any():
        raise VSynthError(f"frame {int(np.argmax(bad))} holds a NaN or infinite coordinate", path=p)
    return a


def _do_export(a, fmt: str) -> int:
    from vsynth.animation.export import export_job
    from vsynth.synthesis.result import Result

    out = Path(a.output)
    if fmt in _FILE_SUFFIXES and out.suffix.lower() not in _FILE_SUFFIXES[fmt]:  # the rule of vsynth.io.paths
        from vsynth.io.paths import output_file

        out = output_file(a.output, suffix=_FILE_SUFFIXES[fmt][0], what=f"{fmt} export", force=a.force)
    if out.exists() and not a.force:
        raise VSynthError("already exists; pass --force to overwrite it", path=out)
    from vsynth.io.files import check_output_path

    check_output_path(out, directory=fmt in ("obj", "ply"))
    signals.final_output(out)
    video_only = [n for n, v in (("--side-by-side", a.side_by_side), ("--real", a.real), ("--teeth", a.teeth))
                  if v]
    if video_only and fmt != "mp4":
        raise ParameterError(f"{', '.join(video_only)} only apply to --format mp4")
    if (a.photo or a.points) and fmt != "photo":
        raise ParameterError("--photo/--points only apply to --format photo")
    if a.labels and fmt not in ("mp4", "photo"):
        raise ParameterError("--labels only applies to the video formats (mp4, photo)")
    if a.size and fmt not in ("mp4", "photo"):
        raise ParameterError("--size only applies to the video formats (mp4, photo)")
    if a.jaw and fmt != "gltf":
        raise ParameterError("--jaw only applies to --format gltf")
    if a.rig and fmt not in ("arkit", "livelink", "arkit-gltf"):
        raise ParameterError("--rig only applies to the ARKit formats (arkit, livelink, arkit-gltf)")
    if fmt == "photo" and a.size and a.photo:
        raise ParameterError("--size applies to the demo photo only; resize your photo instead")
    if fmt == "photo" and a.points and not a.photo:
        raise ParameterError("--points needs --photo, the photo they were marked on (--photo alone finds them "
                             "with FaceMesh)")
    if not 1 <= a.modes <= 10000:
        raise ParameterError(f"--modes {a.modes} must be at least 1")
    result = Result.load(a.result)
    model = None
    if a.model:
        from vsynth.model import load_model

        model = load_model(a.model)
        _check_model_matches(model, result, a.model)
    real = _real(a.real, result.meshes.shape[1]) if a.real else None
    size = _size(a.size) if a.size else None
    kw = dict(force=a.force, n_modes=a.modes, jaw=True if a.jaw else None, model=model, labels=a.labels)
    if a.rig:
        kw["rig"] = a.rig
    if fmt == "mp4":
        kw.update(side_by_side=a.side_by_side or real is not None, real=real, teeth=a.teeth, size=size or (640, 480))
    if fmt == "photo":
        if a.photo:
            kw.update(photo=a.photo, points=a.points)
        else:
            from vsynth.animation.jaw import JawModel
            from vsynth.animation.photo import mesh_ties
            from vsynth.animation.portrait import portrait_photo

            jaw = JawModel.for_result(result, model)
            img, pts = portrait_photo(size, **mesh_ties(jaw, model))
            kw.update(photo=img, points=pts, jaw=jaw)
    path = run_job(export_job(result, fmt, out, **kw), a.quiet)
    print(f"wrote {path}")
    return 0


def _check_model_matches(model, result, path) -> None:
    """A --model must be the one the result was synthesised with (same corpus and vertex count)."""
    from vsynth.errors import ModelError

    fp = result.meta.get("model_fingerprint")
    if result.meshes.shape[1] != model.n_vertices:
        raise ModelError(f"this model has {model.n_vertices} vertices but the result's meshes have "
                         f"{result.meshes.shape[1]}", path=path)
    if fp and fp != model.corpus_fingerprint:
        raise ModelError(f"this model was built from another corpus (fingerprint {model.corpus_fingerprint[:12]}) "
                         f"than the result's model ({str(fp)[:12]})", path=path)


def cmd_export(a) -> int:
    return _do_export(a, _format_of(a))


def cmd_render(a) -> int:
    a.format = "photo" if (a.photo or a.points or a.demo_photo) else "mp4"
    a.jaw = False
    a.rig = None
    a.modes = 20
    return _do_export(a, a.format)


def _video_options(p) -> None:
    p.add_argument("--side-by-side", action="store_true",
                   help="mp4: the real sequence (the result's ground truth or --real) beside the synthetic one")
    p.add_argument("--real", metavar="NPY", help="mp4: real meshes [frames, vertices, 3] to show beside the result")
    p.add_argument("--labels", action="store_true", help="burn in the phone label and time")
    p.add_argument("--teeth", action="store_true", help="mp4: draw the lower teeth posed by the fitted jaw")
    p.add_argument("--size", metavar="WxH", help="video size of one view (mp4, 640x480) or of the default "
                   "portrait (photo, 480x480)")
    p.add_argument("--photo", metavar="IMAGE", help="photo: the face photograph to warp")
    p.add_argument("--points", metavar="JSON", help="photo: its 2-D correspondences (docs/export.md; default: "
                   "FaceMesh on the photo)")
    p.add_argument("--model", metavar="MODEL", help="model file: regions and jaw extremes for imported corpora")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def register(sub) -> None:
    from vsynth.animation.export import FORMATS

    e = sub.add_parser("export", help="write a result as OBJ/PLY frames, .npy, glTF, keyframes, or video",
                       description="Write a synthesis result for other software.  Formats: obj, ply (a folder of "
                                   "frame_00000.* files), npy (frames x vertices x 3 float32), gltf (.glb with PCA "
                                   "morph targets and animated weights), json/tsv (timed phone and state "
                                   "keyframes), mp4 (rendered video with audio), photo (photo-warped video), "
                                   "arkit (.csv/.json of the 52 ARKit blendshape weights per frame), "
                                   "livelink (Unreal's Live Link Face CSV), arkit-gltf (.glb with ARKit-named "
                                   "morph targets and their animation); "
                                   "docs/export.md.")
    e.add_argument("result", help="result file (.npz) from 'vsynth synth'")
    e.add_argument("--format", "-f", choices=FORMATS, help="output format (default: from the output suffix)")
    e.add_argument("-o", "--output", required=True, help="output file, or folder for obj/ply")
    e.add_argument("--modes", type=int, default=20, help="gltf: PCA modes exported as morph targets (20)")
    e.add_argument("--jaw", action="store_true", help="gltf: add the jaw opening (and lower teeth) as a morph target")
    e.add_argument("--rig", metavar="RIG", help="arkit/livelink/arkit-gltf: ARKit-named shapes on the result's mesh "
                   "(.glb/.gltf with targetNames, a folder of OBJ/PLY named as the shapes beside neutral.obj, or "
                   "a JSON mapping; docs/export.md); default the virtual speaker's")
    _video_options(e)
    e.set_defaults(func=cmd_export)

    r = sub.add_parser("render", help="render a result to MP4 with its audio (or warp a photo with --photo)",
                       description="Shortcut for 'vsynth export --format mp4' (or '--format photo' when --photo/"
                                   "--points or --demo-photo is given).")
    r.add_argument("result", help="result file (.npz)")
    r.add_argument("-o", "--output", required=True, help="output .mp4")
    r.add_argument("--demo-photo", action="store_true", help="photo mode with the bundled portrait photograph")
    _video_options(r)
    r.set_defaults(func=cmd_render)
