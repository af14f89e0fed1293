"""The hostile-input campaign in the test suite: a seeded sample of every root cause, and SIGTERM at 20
random moments from launch on (``scripts/fuzz_campaign.py`` runs every case; docs/reliability.md has its
numbers).

Each case is a separate ``vsynth`` process under an address-space and a CPU-time limit
(``_fuzz.run_case``), judged as a user meets it: exit 2 with exactly one ``vsynth: error:`` line naming
the file, or a valid output; never a traceback, a signal, a leftover temporary file, an empty folder or a
file written outside the output.  The generators are in ``_fuzz_cases.py``, one per root cause.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

SAMPLE = Path(__file__).with_name("_fuzz_sample.py")


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """Both samples, run by ``_fuzz_sample.py`` in a fresh interpreter (see its docstring for why)."""
    work = tmp_path_factory.mktemp("fuzz")
    p = subprocess.run([sys.executable, str(SAMPLE), str(work)], capture_output=True, text=True, timeout=3000,
                       env={**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(SAMPLE.parents[2]),
                                                                                    os.environ.get("PYTHONPATH")]))})
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _failures(rows) -> str:
    return "\n".join(f"{r['cause']} {r['name']}: {r['reason']}" for r in rows if not r["held"])


def test_a_sample_of_every_root_cause_holds(campaign):
    rows = campaign["sample"]
    assert campaign["causes"] == campaign["expected_causes"]
    assert not _failures(rows), _failures(rows)
    assert any(r["rc"] == 2 for r in rows) and any(r["rc"] == 0 for r in rows)  # both verdicts were exercised


def test_sigterm_at_20_random_moments_exits_143_with_one_line(campaign):
    """SIGTERM at seeded random moments, half of them in the first 0.3 s, to five commands: exit 143 with
    ``vsynth: terminated (SIGTERM)`` alone on stderr and nothing left behind, or a complete output if the
    command finished first.  The launcher blocks the signals until vsynth has its handlers (a signal that
    arrives while the interpreter itself starts stays pending; see docs/reliability.md)."""
    rows = campaign["sigterm"]
    assert len(rows) == 20 and sum(r["signal_at"] < 0.3 for r in rows) == 10
    assert not _failures(rows), _failures(rows)
    # no command is done 0.3 s after launch: a signal sent by then must give 143 (judged by when it was sent: on a
    # loaded machine the harness's own loop can send it late, and then a command may have finished first)
    early = [r for r in rows if r["signalled"] and r["sent_at"] < 0.3]
    assert len(early) >= 5, [(r["name"], r["signal_at"], r["sent_at"], r["rc"]) for r in rows if r["signal_at"] < 0.3]
    bad = [(r["name"], r["signal_at"], r["sent_at"], r["rc"]) for r in early if r["rc"] != 128 + signal.SIGTERM]
    assert not bad, bad
