"""Compile the numba kernels the test suite uses, once, in one process, before the suite runs in parallel.

    python scripts/warm_caches.py

numba writes each kernel's machine code to an on-disk cache the first time it compiles it (``cache=True``; vsynth's
kernels and librosa's).  Several processes compiling the same kernel at once in a fresh install can leave a
corrupt cache entry, and every later process that loads it crashes (SIGSEGV in librosa's ``yin``: a fresh-clone CI
run under ``pytest -n 2`` lost nine tests that way).  This script runs the paths that compile them (a one-sentence
virtual speaker, a tiny model, one synthesis and one live push) in a temporary folder, so the parallel suite only
reads the caches.  ``scripts/setup.sh test`` runs it before pytest.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    t = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="vsynth-warm-") as tmp:
        os.environ["VSYNTH_CACHE_DIR"] = str(Path(tmp) / "cache")
        from vsynth.corpus import load_corpus
        from vsynth.jobs import run
        from vsynth.live import LiveSynthesiser
        from vsynth.live.stream import PhoneStream
        from vsynth.model import build
        from vsynth.speaker.generate import generate_corpus
        from vsynth.synthesis import synthesise

        corpus = load_corpus(run(generate_corpus(Path(tmp) / "c", n_sentences=2)))
        model = build(corpus, n_states=20, n_components=8, n_dims=4)
        y, sr = corpus.audio(0)
        synthesise(model, y, sr, corpus.segments[0])
        live = LiveSynthesiser(model, sr=sr, phones=PhoneStream(corpus.segments[0]), lag_frames=2)
        live.push(y, final=True)
    print(f"warm_caches: compiled kernels cached in {time.perf_counter() - t:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
