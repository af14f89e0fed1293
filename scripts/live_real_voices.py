"""Live mode on the real human recordings, as it was and as it is (a report: nothing here chooses a default).

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/live_real_voices.py MODEL.npz [--lag 2] [--chunk-ms 20]

Each recording of :data:`vsynth.evaluation.real_voices.RECORDINGS` with its ground truth (the virtual speaker
articulating the recording's own phones and prosody, as ``vsynth evaluate`` scores them) is streamed through
:class:`vsynth.live.LiveSynthesiser` (the recording's phones, ``--lag`` frames, ``--chunk-ms`` chunks, no shedding)
with live mode's settings before its fixed-lag posteriors (the decided states, gain 1) and with the defaults; the
offline hybrid and viseme interpolation are printed beside them.  Live mode's settings were chosen on validation
(``scripts/choose_live.py``) before this ran.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))


def main(argv=None) -> int:
    from compare_frontends import live_vertices

    from vsynth.evaluation.baselines import predict
    from vsynth.evaluation.metrics import score
    from vsynth.evaluation.real_voices import real_takes
    from vsynth.model import load_model
    from vsynth.synthesis import SynthesisConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model")
    ap.add_argument("--lag", type=int, default=2)
    ap.add_argument("--chunk-ms", type=float, default=20.0)
    a = ap.parse_args(argv)
    model = load_model(a.model)
    before = SynthesisConfig(live_posterior_temperature=0.0, articulation_gain=1.0)
    print("| recording | live before: LVE, lip r | live now | offline interpolation | offline hybrid |")
    print("|---|---|---|---|---|")
    for rec, sp in real_takes():
        cells = []
        for run in (before, SynthesisConfig(), "interpolation", "hybrid"):
            if isinstance(run, str):
                p = predict(run, model, sp.audio, sp.sr, sp.segments, truth=sp.frames)
            else:
                p = live_vertices(model, sp.audio, sp.sr, sp.segments, lag=a.lag, chunk_ms=a.chunk_ms, config=run)
            n = min(len(p), len(sp.frames))
            s = score(p[:n], sp.frames[:n], regions=model.regions, fps=model.fps, segments=sp.segments)
            cells.append(f"{s['lve_mm2']:.2f} mm², {s['lip_open_r']:.2f}")
        print(f"| {rec.name} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
