"""OS failures, signals and races: one clear line and exit 2 (or 128+signal), nothing left behind,
nothing already there replaced without --force."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from _reliability import assert_clean_failure, cli_command, cli_env, leftovers, run_cli

from vsynth.errors import VSynthError
from vsynth.io.files import atomic_directory, atomic_file, file_lock, rename_noreplace


def _full_disk(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _read_only(*args, **kwargs):
    raise OSError(errno.EROFS, os.strerror(errno.EROFS))


@pytest.fixture(scope="module")
def synth_inputs(small_corpus, tmp_path_factory):
    """A wav and label file of a corpus sentence."""
    from vsynth.io.audio import write_wav
    from vsynth.io.labels import write_labels

    d = tmp_path_factory.mktemp("synth-in")
    y, sr = small_corpus.audio(3)
    write_wav(d / "s.wav", y, sr)
    write_labels(d / "s.lab", small_corpus.segments[3], format="lab")
    return d / "s.wav", d / "s.lab"


def _main(args, capsys):
    from vsynth.cli import main

    rc = main([str(a) for a in args])
    return rc, capsys.readouterr().err


# ----------------------------------------------------------------------------- in-process OS failures
def test_full_disk_during_corpus_demo(tmp_path, capsys, monkeypatch):
    from vsynth.io.npfiles import NpyStreamWriter

    monkeypatch.setattr(NpyStreamWriter, "append", _full_disk)
    out = tmp_path / "c"
    rc, err = _main(["corpus", "demo", "-o", out, "--sentences", 1, "-q", "--no-pca"], capsys)
    assert_clean_failure(rc, err, needle="the disk is full")
    assert str(out) in err and not out.exists() and not leftovers(tmp_path) and not list(tmp_path.iterdir())


@pytest.mark.parametrize("fail, needle", [(_full_disk, "the disk is full"), (_read_only, "read-only")])
def test_os_failure_during_synth(fail, needle, small_model_path, synth_inputs, tmp_path, capsys, monkeypatch):
    import vsynth.io.npfiles as files

    wav, lab = synth_inputs
    monkeypatch.setattr(files, "_savez", fail)  # every .npz vsynth writes goes through it
    out = tmp_path / "r.npz"
    rc, err = _main(["synth", small_model_path, wav, "--phones", lab, "-o", out, "-q"], capsys)
    assert_clean_failure(rc, err, needle=needle)
    assert str(out) in err and not list(tmp_path.iterdir())


def test_synth_obj_failure_leaves_no_npz(small_model_path, synth_inputs, tmp_path, capsys, monkeypatch):
    import vsynth.animation.export as export

    wav, lab = synth_inputs
    monkeypatch.setattr(export, "_obj_text", _full_disk)
    out, obj = tmp_path / "r.npz", tmp_path / "frames"
    rc, err = _main(["synth", small_model_path, wav, "--phones", lab, "-o", out, "--obj", obj, "-q"], capsys)
    assert_clean_failure(rc, err, needle="the disk is full")
    assert not out.exists() and not obj.exists() and not list(tmp_path.iterdir())


def test_read_only_export(small_model, small_corpus, tmp_path, capsys, monkeypatch):
    from vsynth.synthesis import synthesise

    y, sr = small_corpus.audio(3)
    res = synthesise(small_model, y, sr, small_corpus.segments[3]).save(tmp_path / "r.npz")
    import vsynth.io.files as io_mod

    monkeypatch.setattr(io_mod.np, "save", _read_only)
    rc, err = _main(["export", res, "-o", tmp_path / "m.npy", "-q"], capsys)
    assert_clean_failure(rc, err, needle="read-only")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npz"]


def test_output_paths_that_cannot_be(small_model_path, synth_inputs, tmp_path, capsys, monkeypatch):
    wav, lab = synth_inputs
    (tmp_path / "afile").write_text("x")
    # -o whose parent is a file (synth and build, refused before any work)
    rc, err = _main(["synth", small_model_path, wav, "--phones", lab, "-o", tmp_path / "afile" / "r.npz", "-q"],
                    capsys)
    assert_clean_failure(rc, err, needle="not a directory")
    rc, err = _main(["build", "demo", "-o", tmp_path / "afile" / "sub" / "m.npz", "-q"], capsys)
    assert_clean_failure(rc, err, needle="not a directory")
    # --force onto a directory
    (tmp_path / "adir.npz").mkdir()
    (tmp_path / "adir.npz" / "keep").write_text("mine")
    rc, err = _main(["synth", small_model_path, wav, "--phones", lab, "-o", tmp_path / "adir.npz", "--force", "-q"],
                    capsys)
    line = assert_clean_failure(rc, err)
    assert "is a folder" in line or "is a directory" in line, line
    assert (tmp_path / "adir.npz" / "keep").read_text() == "mine"
    # VSYNTH_CACHE_DIR a file
    monkeypatch.setenv("VSYNTH_CACHE_DIR", str(tmp_path / "afile"))
    rc, err = _main(["corpus", "demo", "--sentences", 1, "-q"], capsys)
    assert_clean_failure(rc, err, needle="VSYNTH_CACHE_DIR")
    assert (tmp_path / "afile").read_text() == "x" and not leftovers(tmp_path)


@pytest.mark.skipif(os.geteuid() != 0 or not Path("/proc/mounts").exists(), reason="mounting a tmpfs needs root")
def test_real_full_tmpfs(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("mount is not allowed here")
    try:
        r = run_cli("corpus", "demo", "-o", mnt / "c", "--sentences", 1, "-q", "--no-pca", timeout=120)
        assert_clean_failure(r.returncode, r.stderr, needle="the disk is full")
        assert list(mnt.iterdir()) == []
        subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
        r = run_cli("corpus", "demo", "-o", mnt / "c", "--sentences", 1, "-q", "--no-pca", timeout=120)
        assert_clean_failure(r.returncode, r.stderr, needle="read-only")
    finally:
        subprocess.run(["umount", str(mnt)])


# ----------------------------------------------------------------------------- races
def test_a_target_that_appears_meanwhile_is_not_replaced(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(VSynthError, match="appeared while"):
        with atomic_directory(target) as tmp:
            (tmp / "a").write_text("second")
            target.mkdir()  # the other writer finished first
            (target / "a").write_text("first")
    assert (target / "a").read_text() == "first" and not leftovers(tmp_path)
    f = tmp_path / "m.npz"
    with pytest.raises(VSynthError, match="appeared while"):
        with atomic_file(f, force=False) as tmp:
            tmp.write_text("second")
            f.write_text("first")
    assert f.read_text() == "first" and not leftovers(tmp_path)
    with atomic_file(f, force=True) as tmp:  # --force replaces
        tmp.write_text("forced")
    assert f.read_text() == "forced"
    (tmp_path / "x").write_text("x")
    with pytest.raises(FileExistsError):
        rename_noreplace(tmp_path / "x", f)
    assert f.read_text() == "forced" and (tmp_path / "x").exists()


def test_file_lock_serialises(tmp_path):
    import threading

    order = []

    def worker(name):
        with file_lock(tmp_path / ".k.lock"):
            order.append(name + "-in")
            time.sleep(0.2)
            order.append(name + "-out")

    threads = [threading.Thread(target=worker, args=(n,)) for n in "ab"]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert order[0][0] == order[1][0] and order[2][0] == order[3][0]  # never interleaved


def test_two_writers_to_the_same_output(tmp_path):
    out = tmp_path / "c"
    cmd = cli_command("corpus", "demo", "-o", out, "--sentences", 1, "-q", "--no-pca")
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=cli_env())
             for _ in range(2)]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    codes = sorted(rc for rc, _ in results)
    assert codes == [0, 2], results
    rc, err = next(r for r in results if r[0] == 2)
    assert_clean_failure(rc, err, needle="already exists")
    from vsynth.corpus import load_corpus

    assert load_corpus(out).n_sentences == 1 and not leftovers(tmp_path)


# ----------------------------------------------------------------------------- signals
def _wait_for(pattern_dir: Path, pattern: str, proc, timeout: float = 90) -> bool:
    t = time.monotonic()
    while time.monotonic() - t < timeout and proc.poll() is None:
        if list(pattern_dir.glob(pattern)):
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_signal_during_corpus_demo_cleans_up(sig, tmp_path):
    out = tmp_path / "c"
    p = subprocess.Popen(cli_command("corpus", "demo", "-o", out, "--sentences", 3, "-q", "--no-pca"),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=cli_env())
    assert _wait_for(tmp_path, ".c.partial-*", p), p.communicate()
    time.sleep(0.3)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + sig, (p.returncode, err)
    assert "Traceback" not in err and "terminated" in err
    assert not out.exists() and not leftovers(tmp_path) and list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")
def test_real_full_and_read_only_outputs(small_model, small_model_path, small_corpus, synth_inputs, tmp_path, capsys):
    from vsynth.synthesis import synthesise

    y, sr = small_corpus.audio(3)
    res = synthesise(small_model, y, sr, small_corpus.segments[3]).save(tmp_path / "r.npz")
    wav, lab = synth_inputs
    mnt = tmp_path / "small"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=32k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("mount is not allowed here")
    try:
        for mode, needle in (("rw", "the disk is full"), ("ro", "read-only")):
            if mode == "ro":
                subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
            # (build writes through the same save_npz as synth; demo is test_real_full_tmpfs)
            cases = [["synth", small_model_path, wav, "--phones", lab, "-o", mnt / "r.npz"]]
            cases += [["export", res, "-f", f, "-o", mnt / f"out.{f}"] for f in ("npy", "obj", "gltf", "mp4")]
            for args in cases:
                rc, err = _main(args + ["-q"], capsys)
                assert_clean_failure(rc, err, needle=needle)
                assert str(mnt) in err and list(mnt.iterdir()) == [], (args, err)
    finally:
        subprocess.run(["umount", str(mnt)])


def test_file_lock_leaves_nothing_and_survives_deletion(tmp_path):
    import threading

    lock = tmp_path / ".k.lock"
    inside, crowded = [], []

    def worker():
        with file_lock(lock):
            inside.append(threading.get_ident())
            crowded.append(len(inside) > 1)  # never two holders at once
            time.sleep(0.05)
            inside.pop()

    threads = [threading.Thread(target=worker) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(crowded) == 6 and not any(crowded)
    assert not lock.exists() and list(tmp_path.iterdir()) == []


def test_a_signal_a_library_turned_into_its_own_error_is_still_the_signal(monkeypatch, capsys):
    """VTK's import machinery catches the signal's exception and raises an ImportError instead (seen with
    SIGTERM 3.3 s into ``export -f mp4``): still exit 143 with one line, not a traceback."""
    import argparse

    import vsynth.cli as cli

    def command(a):
        try:
            signal.raise_signal(signal.SIGTERM)
        except KeyboardInterrupt:
            raise ImportError("Failed to load vtkCommonMath: No module named vtkmodules.vtkCommonCore") from None

    parser = argparse.ArgumentParser()
    parser.set_defaults(func=command)
    monkeypatch.setattr(cli, "make_parser", lambda: parser)
    assert cli.main([]) == 128 + signal.SIGTERM
    assert capsys.readouterr().err == "vsynth: terminated (SIGTERM)\n"
