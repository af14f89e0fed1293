"""Helpers of the reliability and fuzz tests: mutate files, run the CLI, look for leftovers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
LEFTOVER_PATTERNS = (".*.tmp-*", ".*.partial-*", ".*.old-*")


def npz_arrays(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def rewrite_npz(src, dst, *, header=None, **changes) -> Path:
    """Copy a vsynth ``.npz`` to ``dst`` with members replaced (``None`` deletes one).

    ``header`` is a function editing the JSON header dict in place, or a replacement array.
    """
    arrays = npz_arrays(src)
    for k, v in changes.items():
        if v is None:
            arrays.pop(k, None)
        else:
            arrays[k] = v
    if header is not None and not callable(header):
        arrays["header"] = header
    elif header is not None:
        h = json.loads(str(arrays["header"][()]))
        header(h)
        arrays["header"] = np.array(json.dumps(h))
    with open(dst, "wb") as f:
        np.savez(f, **arrays)
    return Path(dst)


def leftovers(*folders) -> list[Path]:
    out = []
    for d in folders:
        d = Path(d)
        if d.is_dir():
            for pat in LEFTOVER_PATTERNS:
                out += list(d.glob(pat))
    return out


def cli_env(**extra) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update({k: str(v) for k, v in extra.items()})
    return env


def cli_command(*args) -> list[str]:
    return [sys.executable, "-c", "import sys; from vsynth.cli import main; sys.exit(main())", *map(str, args)]


def run_cli(*args, timeout: float = 60, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(cli_command(*args), capture_output=True, text=True, timeout=timeout,
                          env=env or cli_env())


def assert_clean_failure(rc: int, err: str, *, needle: str | None = None) -> str:
    """rc 2, exactly one error line on stderr (``vsynth: error: ...``; one-line ``vsynth: warning:``
    notes from before the failure may precede it), no traceback; returns the line."""
    lines = [ln for ln in err.strip().splitlines() if ln.strip() and not ln.startswith("[")
             and not ln.startswith("vsynth: warning:")]
    assert "Traceback" not in err, err
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("vsynth: error:"), (rc, err)
    if needle is not None:
        assert needle in lines[0], lines[0]
    return lines[0]
