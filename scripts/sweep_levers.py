"""Synthesis levers on *training* texts only (validation): the offline hybrid for SynthesisConfig overrides.

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/sweep_levers.py --cache DIR [--model M.npz]
          [--json OUT.json] "" "contact_fraction=1.0" "context_weight=1.0,contact_fraction=1.0" ...

Every validation take of ``choose_posterior.py``'s split (its ``--cache DIR``: the spoken takes, and the model of
the 130 training texts unless ``--model`` is given) is synthesised with each arm's overrides of the defaults
(``key=value`` pairs separated by commas; ``""`` is the defaults).  Prints each arm's LVE per set (same voice,
``flite:awb``, ``festival:ked``), its lip-opening r, the worst set's closure and false closures, and the paired
difference of its LVE from the first arm's over the 66 takes (mean ± standard error, takes better).  The 22
test sentences are never read.  docs/evaluation.md has the run that chose ``contact_fraction``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

METRICS = ("lve_mm2", "lip_open_r", "closure_rate", "false_closure_rate")


def score_sets(model, sets: dict, meshes_of) -> dict:
    """``{set: [shape=(takes, len(METRICS))]}``: each validation take of ``sets`` (choose_posterior's
    ``load_takes``) scored against its truth, its meshes from ``meshes_of(y, sr, segments, truth)``."""
    from choose_frontend import SETS

    from vsynth.evaluation.metrics import score

    out = {}
    for name in SETS:
        rows = []
        for (y, sr), seg, truth in sets[name]:
            p = meshes_of(y, sr, seg, truth)
            n = min(len(p), len(truth))
            s = score(p[:n], truth[:n], regions=model.regions, fps=model.fps, segments=seg)
            rows.append([s[k] for k in METRICS])
        out[name] = np.asarray(rows, np.float64)
    return out


def overrides(arm: str) -> dict:
    """``"key=value,key=value"`` -> SynthesisConfig keyword arguments, each value of its field's type."""
    from vsynth.errors import ParameterError
    from vsynth.synthesis import SynthesisConfig

    base, out = SynthesisConfig(), {}
    for part in filter(None, (p.strip() for p in arm.split(","))):
        key, sep, value = part.partition("=")
        if not sep or not hasattr(base, key):
            raise ParameterError(f"arm {arm!r}: {part!r} is not a SynthesisConfig field=value")
        default = getattr(base, key)
        out[key] = (value in ("1", "true", "True")) if isinstance(default, bool) else \
            value if isinstance(default, str) else type(default)(float(value))
    return out


def main(argv=None) -> int:
    from choose_frontend import SETS
    from choose_posterior import load_takes

    from vsynth.evaluation.baselines import predict
    from vsynth.model import load_model
    from vsynth.synthesis import SynthesisConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", required=True, help="choose_posterior.py's --cache folder")
    ap.add_argument("--model", help="a model of the split's training texts (default: the cache's)")
    ap.add_argument("--json", help="write every take's metrics per arm here")
    ap.add_argument("arms", nargs="+", help='overrides, e.g. "contact_fraction=1.0" ("" = the defaults)')
    a = ap.parse_args(argv)
    cache = Path(a.cache)
    model = load_model(a.model or cache / "model.npz")
    sets = load_takes(cache / "takes.npz")
    results = {}
    for arm in a.arms:
        cfg = SynthesisConfig(**overrides(arm))
        t = time.perf_counter()
        v = results[arm] = score_sets(model, sets, lambda y, sr, seg, truth, cfg=cfg: predict(
            "hybrid", model, y, sr, seg, truth=truth, config=cfg))
        each = {col: {k: float(np.nanmean(v[k][:, col])) for k in SETS} for col in range(len(METRICS))}
        d = np.concatenate([v[k][:, 0] - results[a.arms[0]][k][:, 0] for k in SETS])
        paired = f"{d.mean():+.3f} ± {d.std(ddof=1) / np.sqrt(len(d)):.3f} mm², {(d < 0).sum()}/{len(d)} better" \
            if arm != a.arms[0] else "the reference"
        lve, lip = (" / ".join(f"{each[c][k]:.{n}f}" for k in SETS) for c, n in ((0, 2), (1, 3)))
        print(f"{arm or 'defaults'}: LVE {lve} (mean {np.mean(list(each[0].values())):.3f}) mm²; lip r {lip}; "
              f"closure >= {min(each[2].values()):.2f}; false closures <= {max(each[3].values()):.3f}; "
              f"against the first arm {paired}  ({time.perf_counter() - t:.0f} s)", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps({arm: {k: x.tolist() for k, x in v.items()} for arm, v in results.items()},
                                           indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
