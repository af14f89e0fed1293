"""``vsynth synth``: speech audio and its phones -> a result file (and OBJ frames)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from vsynth.cli import signals
from vsynth.cli.common import add_cluster, add_quiet, add_synthesis_options, cluster_runner, run_job, synthesis_config
from vsynth.errors import ParameterError, VSynthError

__all__ = ["register"]


def cmd_batch(a) -> int:
    from vsynth.model import load_model
    from vsynth.synthesis.batch import SUMMARY, batch_job

    for name, value in (("AUDIO", a.audio), ("-o/--output", a.output), ("--phones", a.phones), ("--text", a.text),
                        ("--obj", a.obj)):
        if value:
            raise ParameterError(f"--batch takes its audio, phones and transcripts from the list; drop {name}")
    if not a.out:
        raise ParameterError("--batch needs --out DIR, the folder of results")
    model = load_model(a.model)
    config = synthesis_config(a)
    with cluster_runner(a) as runner:
        rows = run_job(batch_job(model, a.batch, a.out, config=config, runner=runner, force=a.force), a.quiet)
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    for r in rows:
        if r["status"] == "error":
            print(f"vsynth: warning: {r['id']}: {r['error']}", file=sys.stderr)
    print(", ".join(f"{n} {k}" for k, n in counts.items()) + f"; summary in {Path(a.out) / SUMMARY}")
    return 1 if counts.get("error") else 0


def cmd_synth(a) -> int:
    if a.batch:
        return cmd_batch(a)
    if a.out:
        raise ParameterError("--out is for --batch; a single result is written with -o/--output")
    if not a.audio or not a.output:
        raise ParameterError("synth needs AUDIO and -o/--output (or --batch LIST|DIR --out DIR)")
    from vsynth.io.files import atomic_file, check_output_path
    from vsynth.io.paths import output_file
    from vsynth.model import load_model
    from vsynth.synthesis import synthesise_file

    out = output_file(a.output, suffix=".npz", what="result", force=a.force)
    check_output_path(out)
    if a.obj:
        check_output_path(a.obj, directory=True)
    signals.final_output(out)  # the .npz goes into place last
    model = load_model(a.model)
    result = synthesise_file(model, a.audio, phones=a.phones, text=a.text, config=synthesis_config(a),
                             alphabet=a.alphabet, phone_map=a.phone_map)
    obj_existed = bool(a.obj) and Path(a.obj).exists()
    if obj_existed and not a.force:
        raise VSynthError("already exists; pass --force to overwrite it", path=a.obj)
    try:  # both outputs or neither: the .npz is renamed into place only after the OBJ frames are written
        with atomic_file(out, force=a.force) as tmp:
            result.save(tmp)
            if a.obj:
                from vsynth.animation.export import export_obj_sequence

                export_obj_sequence(result.meshes, model.faces, a.obj, force=a.force)
    except BaseException:
        if a.obj and not obj_existed and Path(a.obj).is_dir():
            shutil.rmtree(a.obj, ignore_errors=True)
        raise
    print(result.summary())
    print(f"\nwrote {out}" + (f" and OBJ frames in {a.obj}" if a.obj else ""))
    return 0


def register(sub) -> None:
    s = sub.add_parser("synth", help="synthesise lower-face motion for speech")
    s.add_argument("model", help="model file from 'vsynth build' (NAME finds NAME.npz)")
    s.add_argument("audio", nargs="?", help="speech audio (WAV, FLAC...)")
    g = s.add_mutually_exclusive_group(required=False)
    g.add_argument("--phones", help="phone label file (TextGrid, .lab, MOCHA, CSV, JSON)")
    g.add_argument("--text", help="transcript: phones by eSpeak NG, aligned to the audio")
    s.add_argument("--alphabet", default="auto", help="phone alphabet of --phones (auto)")
    s.add_argument("--phone-map", help="two-column file: label -> project phone, overriding the label mapping")
    s.add_argument("-o", "--output", help="result file (.npz appended when missing)")
    s.add_argument("--obj", help="also write an OBJ sequence to this folder")
    s.add_argument("--force", action="store_true")
    s.add_argument("--batch", metavar="LIST.csv|DIR",
                   help="synthesise many utterances: a CSV (audio, optional id, labels, text columns) or a folder of "
                        "audio files with label files or .txt transcripts of the same name; rows already done are "
                        "skipped (--force: redone)")
    s.add_argument("--out", metavar="DIR", help="with --batch: the folder of results (ID.npz) and summary.csv")
    add_cluster(s)
    add_quiet(s)
    add_synthesis_options(s)
    s.set_defaults(func=cmd_synth)
