"""Helpers for the benchmark scripts: run a Python snippet in a fresh process and report its
wall time and peak resident memory (ru_maxrss of the child)."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_child(code: str, *, env: dict | None = None) -> dict:
    """Run ``code`` in a new interpreter; it may print one JSON line prefixed 'RESULT '."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t
    if out.returncode != 0:
        sys.stderr.write(out.stdout + out.stderr)
        raise SystemExit(f"benchmark child failed with exit code {out.returncode}")
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    res = {}
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            res = json.loads(line[7:])
    res["wall_s"] = wall
    res["peak_rss_gb"] = max(peak, before) / 1024 ** 2  # ru_maxrss is in KiB on Linux
    return res
