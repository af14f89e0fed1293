"""Live mode's state-posterior temperature and articulation gain on *training* texts only (validation).

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/choose_live.py --cache DIR [--model M.npz]
          [--arms 0,1 0.2,1.3 0.3,1.3] [--lag 2] [--chunk-ms 20]

Every validation take of ``choose_posterior.py``'s split (its ``--cache DIR``: the spoken takes, and the model
of the 130 training texts unless ``--model`` is given) is streamed through :class:`vsynth.live.LiveSynthesiser`
(label-file phones, ``--lag`` frames, ``--chunk-ms`` chunks, no shedding) with each arm's
``posterior_temperature`` and ``articulation_gain`` (a temperature of 0: the decided states alone, live mode
before its fixed-lag posteriors).  Prints each arm's LVE, lip-opening r, closure and false closures per set and
the mean LVE over the sets; docs/evaluation.md has the run and the choice.  An arm with ``=`` is a set of
``SynthesisConfig`` overrides as ``sweep_levers.py`` takes them (``""``: the defaults).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from choose_frontend import SETS  # noqa: E402


def _join(values: dict, fmt: str) -> str:
    return " / ".join(format(values[k], fmt) for k in SETS)


def main(argv=None) -> int:
    from choose_posterior import load_takes
    from compare_frontends import live_vertices
    from sweep_levers import overrides, score_sets

    from vsynth.model import load_model
    from vsynth.synthesis import SynthesisConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", required=True, help="choose_posterior.py's --cache folder")
    ap.add_argument("--model", help="a model of the split's training texts (default: the cache's)")
    ap.add_argument("--arms", nargs="+", default=["0,1", "0.2,1.3", "0.3,1.3"],
                    help="temperature,gain pairs, or sweep_levers.py's key=value,... overrides of the defaults")
    ap.add_argument("--lag", type=int, default=2)
    ap.add_argument("--chunk-ms", type=float, default=20.0)
    a = ap.parse_args(argv)
    cache = Path(a.cache)
    model = load_model(a.model or cache / "model.npz")
    sets = load_takes(cache / "takes.npz")
    for arm in a.arms:
        if "=" in arm or not arm:
            cfg = SynthesisConfig(**overrides(arm))
        else:
            tau, gain = (float(x) for x in arm.split(","))
            cfg = SynthesisConfig(live_posterior_temperature=tau, articulation_gain=gain)
        name = arm or "defaults"
        t = time.perf_counter()
        v = score_sets(model, sets, lambda y, sr, seg, truth, cfg=cfg: live_vertices(
            model, y, sr, seg, lag=a.lag, chunk_ms=a.chunk_ms, config=cfg))
        each = {col: {k: float(np.nanmean(v[k][:, col])) for k in SETS} for col in range(4)}
        mean = np.mean(list(each[0].values()))
        print(f"{name}: LVE {_join(each[0], '.2f')} (mean {mean:.2f}) mm²; "
              f"lip r {_join(each[1], '.3f')}; closure {_join(each[2], '.2f')}; "
              f"false closures {_join(each[3], '.3f')}  ({time.perf_counter() - t:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
