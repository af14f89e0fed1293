"""Signals at random points of demo, build and export, and concurrent builds to one output.

Each run ends either in success (a complete, loadable output) or with exit 128+signal; never a
traceback or core dump, never a temp file or partial folder left, never an existing output
changed unless the command finished with --force.  The delays are seeded (reproducible).
"""

from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest
from _reliability import assert_clean_failure, cli_command, cli_env, leftovers


@pytest.fixture(scope="module")
def one_sentence_corpus(tmp_path_factory):
    from vsynth.jobs import run
    from vsynth.speaker.generate import generate_corpus

    return run(generate_corpus(tmp_path_factory.mktemp("sig") / "c", n_sentences=1))


@pytest.fixture(scope="module")
def result_path(small_model, small_corpus, tmp_path_factory):
    from vsynth.synthesis import synthesise

    y, sr = small_corpus.audio(0)
    return synthesise(small_model, y, sr, small_corpus.segments[0]).save(tmp_path_factory.mktemp("res") / "r.npz")


def _interrupt(args, delay: float, sig: int, timeout: float = 120):
    p = subprocess.Popen(cli_command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=cli_env())
    try:
        p.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        p.send_signal(sig)
    _, err = p.communicate(timeout=timeout)
    assert "Traceback" not in err and p.returncode in (0, 128 + sig), (args, delay, p.returncode, err)
    assert p.returncode >= 0, f"killed by signal {-p.returncode} (core dump?)"
    return p.returncode


def test_signals_at_random_points(one_sentence_corpus, result_path, tmp_path):
    from vsynth.corpus import load_corpus
    from vsynth.model import load_model

    rng = np.random.default_rng(2026)
    sigs = [signal.SIGTERM, signal.SIGHUP, signal.SIGINT]
    # demo
    out = tmp_path / "demo"
    delay, sig = float(rng.uniform(2.0, 6.0)), sigs[rng.integers(3)]
    rc = _interrupt(["corpus", "demo", "-o", out, "--sentences", 2, "-q", "--no-pca"], delay, sig)
    assert (rc == 0) == out.exists(), (delay, sig)
    if rc == 0:
        load_corpus(out)
    # build
    model = tmp_path / "m.npz"
    delay, sig = float(rng.uniform(2.0, 6.0)), sigs[rng.integers(3)]
    rc = _interrupt(["build", one_sentence_corpus, "-o", model, "--states", 20, "--components", 8, "--dims", 4, "-q"],
                    delay, sig)
    assert (rc == 0) == model.exists(), (delay, sig)
    if rc == 0:
        load_model(model)
    # export onto an existing folder with --force: untouched unless the export finished
    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "mine.txt").write_text("keep")
    delay, sig = float(rng.uniform(2.0, 4.0)), sigs[rng.integers(3)]
    rc = _interrupt(["export", result_path, "-f", "obj", "-o", folder, "--force", "-q"], delay, sig)
    if rc == 0:
        assert not (folder / "mine.txt").exists() and list(folder.glob("frame_*.obj"))
    else:
        assert sorted(p.name for p in folder.iterdir()) == ["mine.txt"]
    assert not leftovers(tmp_path), leftovers(tmp_path)


def test_concurrent_builds_to_one_output(one_sentence_corpus, tmp_path):
    from vsynth.model import load_model

    out = tmp_path / "m.npz"
    procs = [subprocess.Popen(cli_command("build", one_sentence_corpus, "-o", out, "--states", 20, "--components",
                                          8, "--dims", 4, "--seed", seed, "-q"),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=cli_env())
             for seed in (1, 2)]
    t = time.monotonic()
    results = [(p.wait(timeout=180), p.communicate()[1], seed) for p, seed in zip(procs, (1, 2))]
    assert time.monotonic() - t < 180
    codes = sorted(rc for rc, _, _ in results)
    assert codes == [0, 2], results
    rc, err, _ = next(r for r in results if r[0] == 2)
    assert_clean_failure(rc, err, needle="already exists")
    winner = next(seed for rc, _, seed in results if rc == 0)
    assert load_model(out).config.random_state == winner and not leftovers(tmp_path)


def test_concurrent_cache_users_share_one_corpus(tmp_path):
    cache = tmp_path / "cache"
    env = cli_env(VSYNTH_CACHE_DIR=cache)
    procs = [subprocess.Popen(cli_command("corpus", "demo", "--sentences", 1, "--seed", 5, "--no-pca"),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    results = [(p.wait(timeout=180), p.communicate()[1]) for p in procs]
    assert [rc for rc, _ in results] == [0, 0], results
    assert sum("using cached corpus" in err for _, err in results) == 1, results  # generated once, then shared
    assert "Traceback" not in "".join(err for _, err in results) and not leftovers(cache)


@pytest.mark.parametrize("command", ["build", "export"])
def test_a_signal_while_the_output_is_moved_into_place_comes_too_late(command, one_sentence_corpus, result_path,
                                                                      tmp_path, monkeypatch):
    """SIGTERM during the rename that puts the output in place (a file for build, a folder for export): the
    output is complete, so the command succeeds (exit 0) rather than reporting a failure beside a finished
    output; CI once saw ``corpus demo`` exit 143 with its folder complete."""
    import os

    from vsynth.cli import main
    from vsynth.io import files
    from vsynth.model import load_model

    real = files.rename_noreplace

    def rename_then_signal(tmp, target):
        real(tmp, target)
        os.kill(os.getpid(), signal.SIGTERM)  # handled at the next bytecode: inside the commit

    monkeypatch.setattr(files, "rename_noreplace", rename_then_signal)
    if command == "build":
        out = tmp_path / "m.npz"
        argv = ["build", str(one_sentence_corpus), "-o", str(out), "--states", "20", "--components", "8", "--dims",
                "4", "-q"]
    else:
        out = tmp_path / "frames"
        argv = ["export", str(result_path), "-f", "obj", "-o", str(out), "-q"]
    assert main(argv) == 0
    if command == "build":
        load_model(out)
    else:
        assert list(out.glob("frame_*.obj"))
    assert not leftovers(tmp_path), leftovers(tmp_path)
