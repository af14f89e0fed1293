"""Run the campaign's test sample in a fresh interpreter (``python _fuzz_sample.py WORK``), print JSON.

The suite's own process has Qt, Dask and thread pools alive by the time these tests run, and grows to
gigabytes: forking the cases from there inherits its peak RSS (``ru_maxrss`` survives ``execve``) and can
deadlock a child between fork and exec in a fork handler (a full-suite run hung there).  A small
single-purpose process forks them instead, as ``scripts/fuzz_campaign.py`` does.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _fuzz import build_fixtures, run_cases  # noqa: E402
from _fuzz_cases import GENERATORS, signals_at_startup  # noqa: E402

PER_CAUSE = 3  # cases drawn from each generator (seeded): the suite stays near a minute of CPU


def sample(fx, *, seed: int = 2027) -> list:
    rng = np.random.default_rng(seed)
    out = []
    for letter, gen in GENERATORS.items():
        if letter == "K":  # all of them, in the SIGTERM test
            continue
        cases = list(gen(fx, np.random.default_rng([27, ord(letter)])))
        pick = rng.choice(len(cases), size=min(PER_CAUSE, len(cases)), replace=False)
        out += [cases[i] for i in sorted(pick)]
    return out


def _row(o) -> dict:
    return {"cause": o.case.cause, "name": o.case.name, "held": bool(o.held), "reason": o.reason,
            "rc": o.rc, "signalled": bool(o.signalled), "signal_at": o.case.signal_at, "sent_at": o.sent_at}


def main(work: str) -> int:
    work = Path(work)
    fx = build_fixtures(work / "fixtures")
    cases = sample(fx)
    signals = list(signals_at_startup(fx, np.random.default_rng([27, ord("K")])))
    out = {"causes": sorted({c.cause for c in cases}), "expected_causes": sorted(set(GENERATORS) - {"K"}),
           "sample": [_row(o) for o in run_cases(cases, work / "sample", fx, jobs=2)],
           "sigterm": [_row(o) for o in run_cases(signals, work / "sigterm", fx, jobs=2)]}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
