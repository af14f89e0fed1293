"""Work on a real Dask cluster (two worker processes started here, on 127.0.0.1): the same results as in-process,
a worker killed mid-job, a scheduler that cannot be reached."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from vsynth.cluster import ClusterError, ClusterSpec, cluster_spec, connect, parse_cluster
from vsynth.errors import ParameterError
from vsynth.jobs import run


@pytest.fixture(scope="module")
def runner():
    """A LocalCluster of two worker processes (one thread each), shared by this module's tests."""
    with connect("local:2") as r:
        yield r


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _kill_one_worker(runner) -> int:
    """SIGKILL one worker process (its nanny starts a new one); returns its pid."""
    pids = runner.client.run(os.getpid)
    pid = sorted(pids.values())[0]
    os.kill(pid, signal.SIGKILL)
    return pid


def test_parse_cluster_values():
    assert parse_cluster(None) is None and parse_cluster("") is None and parse_cluster("none") is None
    assert parse_cluster("local:3") == ClusterSpec(n_workers=3)
    assert parse_cluster("local").n_workers == (os.cpu_count() or 1)
    assert parse_cluster("tcp://10.0.0.2:8786") == ClusterSpec(address="tcp://10.0.0.2:8786")
    for bad in ("local:0", "local:x", "10.0.0.2:8786", "http://x:1"):
        with pytest.raises(ParameterError, match="--cluster"):
            parse_cluster(bad)


def test_environment_variable_says_where_work_runs(monkeypatch):
    monkeypatch.setenv("VSYNTH_CLUSTER", "local:2")
    assert cluster_spec() == ClusterSpec(n_workers=2)
    assert cluster_spec("none") is None  # the option wins over the environment
    monkeypatch.delenv("VSYNTH_CLUSTER")
    assert cluster_spec() is None


def test_peak_memory_is_the_workers_own_not_the_spawning_clients():
    """A process spawned (fork + exec, as Dask starts workers) from a large one reports its own peak."""
    import multiprocessing

    from vsynth.cluster import worker_peak_rss_gb

    ballast = np.ones(96 * 2 ** 20)  # 768 MB resident here when the child is spawned
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        child = pool.apply(worker_peak_rss_gb)
        grown = pool.apply(_peak_after_touching, (512,))
    assert 0.0 < child < 0.5, child
    assert grown > child + 0.4, (child, grown)
    del ballast


def _peak_after_touching(mb: int) -> float:
    from vsynth.cluster import worker_peak_rss_gb

    block = np.ones(mb * 2 ** 17)
    block += 1.0
    return worker_peak_rss_gb()


def test_workers_report_the_peak_of_their_tasks(runner):
    from vsynth.cluster import worker_peak_rss_gb

    before = runner.client.run(worker_peak_rss_gb)
    run(runner.map(_peak_after_touching, [512, 512]))
    after = runner.client.run(worker_peak_rss_gb)
    assert max(after.values()) > min(before.values()) + 0.4, (before, after)


def test_workers_run_blas_on_one_thread(runner):
    from threadpoolctl import threadpool_info

    threads = runner.client.run(lambda: sorted({i["num_threads"] for i in threadpool_info()
                                                if i["user_api"] == "blas"}))
    assert len(threads) == 2 and all(t == [1] for t in threads.values())


def _page_faults_of_reused_arrays() -> int:
    """Minor page faults while an 8 MB array is made and freed 20 times (after one warm-up)."""
    import resource

    a = np.ones(1_000_000)
    del a
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        a = np.ones(1_000_000)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_workers_reuse_freed_memory_despite_the_nannys_malloc_setting(runner):
    # the nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536: without the plugin's mallopt every such
    # array is a fresh mapping (about 18,000 faults here), and a task's numpy temporaries cost 1.5x the time
    env = runner.client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
    faults = runner.client.run(_page_faults_of_reused_arrays)
    assert len(faults) == 2 and set(env.values()) == {"65536"}
    assert max(faults.values()) < 2000, faults


def test_put_sends_the_object_to_every_worker_under_one_key(runner):
    data = np.arange(1_000_000, dtype=np.float32)
    ref = runner.put(data)
    holders = runner.client.who_has([ref])[ref.key]
    assert len(holders) == 2  # each worker has its own copy before any task asks for it
    sums = run(runner.map(lambda i, a: float(a[i::2].sum()), [0, 1, 0, 1], ref))
    assert sums == [float(data[0::2].sum()), float(data[1::2].sum())] * 2


def test_put_to_a_worker_that_has_gone_falls_back_to_the_workers_still_there(runner, monkeypatch):
    import dask

    listed = runner.client.scheduler_info

    def with_a_gone_worker(**kwargs):  # a worker listed a moment ago, nothing listening there now
        info = dict(listed(**kwargs))
        return {**info, "workers": {**info["workers"], "tcp://127.0.0.1:9": {}}}

    monkeypatch.setattr(runner.client, "scheduler_info", with_a_gone_worker)
    # a direct scatter waits for its workers up to the client's timeout (the connect timeout when it started, 30 s)
    monkeypatch.setattr(runner.client, "_timeout", 2.0)
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        ref = runner.put(np.arange(10.0))
    monkeypatch.undo()
    assert len(runner.client.who_has([ref])[ref.key]) == 2
    assert run(runner.map(lambda i, a: float(a[i]), [1, 9], ref)) == [1.0, 9.0]


def test_unreachable_scheduler_is_one_error_naming_the_address():
    with pytest.raises(ClusterError, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:9"):
        with connect("tcp://127.0.0.1:9", timeout_s=1):
            pass


def test_a_host_that_does_not_resolve_is_one_error_naming_the_address():
    with pytest.raises(ClusterError, match=r"cannot reach the Dask scheduler at tcp://no-such-host\.invalid:8786"):
        with connect("tcp://no-such-host.invalid:8786", timeout_s=1):
            pass


def test_cli_unreachable_scheduler_is_one_line_and_exit_2(tmp_path):
    env = {**os.environ, "VSYNTH_CLUSTER": "tcp://127.0.0.1:9", "VSYNTH_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-m", "vsynth.cli", "corpus", "demo", "--sentences", "2", "-q",
                          "-o", str(tmp_path / "c")], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "tcp://127.0.0.1:9" in lines[0] and lines[0].startswith("vsynth: error:")
    assert not (tmp_path / "c").exists()


def test_generation_on_the_cluster_is_byte_identical_to_in_process(runner, tmp_path):
    from vsynth.speaker.generate import generate_corpus

    serial = run(generate_corpus(tmp_path / "serial", n_sentences=9, chunk=2))
    parallel = run(generate_corpus(tmp_path / "cluster", n_sentences=9, chunk=2, runner=runner))
    a, b = _files(serial), _files(parallel)
    assert sorted(a) == sorted(b) and "frames.npy" in a
    assert [k for k in a if a[k] != b[k]] == []


def test_generation_survives_a_killed_worker(runner, tmp_path):
    from vsynth.speaker.generate import generate_corpus

    killed = []

    def kill_after_the_first_sentence(p):
        if p.message.startswith("sentence 1:") and not killed:
            killed.append(_kill_one_worker(runner))

    reference = run(generate_corpus(tmp_path / "reference", n_sentences=8, chunk=1))
    out = run(generate_corpus(tmp_path / "c", n_sentences=8, chunk=1, runner=runner), kill_after_the_first_sentence)
    assert killed
    a, b = _files(reference), _files(out)
    assert [k for k in a if a.get(k) != b.get(k)] == [] and sorted(a) == sorted(b)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


def test_map_returns_results_in_order_and_reports_progress(runner):
    progress = []
    out = run(runner.map(np.square, [3, 1, 2], message="squares"), progress.append)
    assert out == [9, 1, 4]
    assert progress[-1].fraction == 1.0 and "2 workers" in progress[-1].message
    progress = []
    assert run(runner.map(np.square, [3, 1], sizes=[4, 1], message="rows"), progress.append) == [9, 1]
    assert progress[-1].message.startswith("rows: 5/5") and sorted(p.fraction for p in progress) in (
        [0.2, 1.0], [0.8, 1.0])  # counted in rows, whichever task finished first


@pytest.fixture(scope="module")
def batch_folder(tmp_path_factory):
    from test_batch import make_batch_folder

    return make_batch_folder(tmp_path_factory.mktemp("batch") / "in", n=5)


def _meshes(out: Path) -> dict[str, np.ndarray]:
    from vsynth.synthesis import Result

    return {p.stem: Result.load(p).meshes for p in sorted(out.glob("*.npz"))}


def test_batch_on_the_cluster_equals_in_process(runner, small_model, batch_folder, tmp_path):
    from vsynth.synthesis.batch import batch_job

    serial = run(batch_job(small_model, batch_folder, tmp_path / "serial"))
    parallel = run(batch_job(small_model, batch_folder, tmp_path / "cluster", runner=runner))
    assert [(r["id"], r["status"]) for r in serial] == [(r["id"], r["status"]) for r in parallel]
    assert len({r["worker"] for r in parallel if r["status"] == "ok"}) == 2  # both workers took rows
    a, b = _meshes(tmp_path / "serial"), _meshes(tmp_path / "cluster")
    assert sorted(a) == sorted(b) == [f"s{i}" for i in range(5)]
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_a_put_just_after_a_worker_died_waits_for_its_replacement(runner):
    """A worker killed just before :meth:`Runner.put`, and gone from the scheduler: the put waits until the
    worker's nanny has started a new one, so both workers hold a copy (with the only copy on one worker, killing
    that one lost the object and every task that needed it)."""
    import time

    _kill_one_worker(runner)
    for _ in range(600):  # until the scheduler has dropped it (polled, no timing asserted)
        if len(runner.client.scheduler_info()["workers"]) < 2:
            break
        time.sleep(0.01)
    ref = runner.put(np.arange(1000.0))
    assert len(runner.client.who_has([ref])[ref.key]) == 2
    assert run(runner.map(lambda i, a: float(a[i]), [1, 999], ref)) == [1.0, 999.0]


def test_batch_survives_a_killed_worker_and_leaves_no_partial_file(runner, small_model, batch_folder, tmp_path):
    from vsynth.synthesis.batch import batch_job

    killed = []

    def kill_after_the_first_row(p):
        if p.step == "batch" and p.fraction > 0 and not killed:
            killed.append(_kill_one_worker(runner))

    rows = run(batch_job(small_model, batch_folder, tmp_path / "out", runner=runner), kill_after_the_first_row)
    assert killed
    assert sorted(r["status"] for r in rows) == ["error"] + ["ok"] * 5
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names[1:] == [f"s{i}.npz" for i in range(5)] + ["summary.csv"]  # no temporary file beside them
    assert names[0].startswith("basis-") and names[0].endswith(".npy")  # the one shared basis


def test_evaluate_on_the_cluster_equals_in_process(runner, small_model):
    from vsynth.evaluation.evaluate import evaluate_job

    kw = dict(n_sentences=3, methods=("interpolation", "hybrid"))
    serial = run(evaluate_job(small_model, **kw))
    parallel = run(evaluate_job(small_model, runner=runner, **kw))
    assert len(serial.rows) == len(parallel.rows) == 3 * 4  # two methods, the oracle path, the second take
    np.testing.assert_equal(parallel.rows, serial.rows)  # exactly (NaN where a metric has no frames, in both)
    np.testing.assert_equal(parallel.curves, serial.curves)
    np.testing.assert_equal(parallel.summary, serial.summary)


def test_build_on_the_cluster_equals_in_process_within_float32_rounding(runner, small_corpus):
    """The landmark build (every pass over the frames is a task), one worker killed after the first MFCC task.
    The tolerance: audio features, shape coefficients and manifold coordinates to 1e-4 of their largest value (float32
    products on one thread against several); at least 99 % of frames in the same state and of transitions the
    same; the means of the states with the same members to 1e-4 of their largest value, their covariances to 1e-4
    (1e-2 when a frame moved: shrinkage toward the pooled covariance) (moments map-reduced over blocks)."""
    from vsynth.model import build

    kw = dict(n_states=60, n_components=30, n_dims=8, manifold_mode="landmark", n_landmarks=400)
    serial = build(small_corpus, **kw)
    progress, killed = [], []

    def kill_after_the_first_task(p):
        progress.append(p)
        if p.step == "features" and "on 2 workers" in p.message and not killed:
            killed.append(_kill_one_worker(runner))

    parallel = build(small_corpus, runner=runner, progress=kill_after_the_first_task, **kw)
    assert killed and any("on 2 workers" in p.message for p in progress)  # the passes ran as tasks

    def close(a, b, rel=1e-4):
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        return a.shape == b.shape and np.abs(a - b).max() <= rel * max(np.abs(a).max(), 1e-12)

    assert close(serial.mfcc, parallel.mfcc)
    assert close(serial.positions, parallel.positions) and close(serial.manifold.Y_, parallel.manifold.Y_)
    # k-means: a frame within rounding of a boundary may change state (0 or 11 of 4,483 frames seen)
    differ = serial.states.labels_ != parallel.states.labels_
    assert differ.mean() <= 0.01, f"{differ.sum()} of {differ.size} frames in another state"
    assert (serial.states.transitions_ != parallel.states.transitions_).mean() <= 0.01
    # the map-reduced Gaussians of every state whose members are the same frames in both builds
    kept = np.setdiff1d(np.arange(60), np.union1d(serial.states.labels_[differ], parallel.states.labels_[differ]))
    assert len(kept) >= 45
    assert close(serial.states.means_[kept], parallel.states.means_[kept])
    # covariances are shrunk toward the pooled one, which a moved frame changes for every state
    assert close(serial.states.covariances_[kept], parallel.states.covariances_[kept],
                 rel=1e-2 if differ.any() else 1e-4)


def test_studio_builds_go_to_the_configured_cluster(small_corpus, monkeypatch, tmp_path):
    """``cached_build_job(..., cluster=True)`` (what the studio runs) builds on ``$VSYNTH_CLUSTER``'s cluster."""
    from vsynth.model import BuildConfig, cached_build_job

    monkeypatch.setenv("VSYNTH_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("VSYNTH_CLUSTER", "local:1")
    progress = []
    config = BuildConfig(n_states=40, n_components=20, n_dims=6)
    model = run(cached_build_job(small_corpus, config, cluster=True), progress.append)
    assert progress[0].step == "cluster" and "local:1" in progress[0].message
    assert any("on 1 workers" in p.message for p in progress) and model.states.n_states == 40


@contextmanager
def _dask_processes(folder: Path, worker_args=()):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, as on a real cluster; the address."""
    import json
    import time

    bin_dir = Path(sys.executable).parent
    info = folder / "scheduler.json"
    procs = [subprocess.Popen([bin_dir / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", info], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        for _ in range(600):  # the scheduler writes its file when it listens (polled, no timing asserted)
            if info.exists() and info.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        procs += [subprocess.Popen([bin_dir / "dask", "worker", address, "--nthreads", "1", "--no-dashboard",
                                    "--name", f"w{i}", *worker_args], stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL, start_new_session=True)
                  for i in range(2)]
        yield address
    finally:
        _stop_groups(procs[::-1])


def _stop_groups(procs) -> None:
    """SIGTERM each process's group (a ``dask worker`` is a nanny with a worker process of its own), wait, then
    SIGKILL whatever of a group is left, so that no process outlives the test, whichever way it ended."""
    import signal

    def signal_group(p, sig):
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            pass

    for p in procs:
        signal_group(p, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pass
        signal_group(p, signal.SIGKILL)  # the group's leftovers (or the process itself, if it hung)
        p.wait(timeout=60)


@pytest.fixture
def scheduler_address(tmp_path):
    with _dask_processes(tmp_path) as address:
        yield address


def test_workers_preloaded_for_synthesis_on_a_scheduler_address(tmp_path):
    """``dask worker --preload vsynth.synthesis.warm`` (docs/scaling.md): the synthesis kernels are loaded before
    any task, and :meth:`Runner.put` through the scheduler gives both workers their copy."""
    def kernels_loaded() -> int:  # defined here: the workers cannot import this test module
        from vsynth.stages import ranking, viterbi

        return len(ranking._dtw_costs_of_lanes.signatures) + len(viterbi._accumulate.signatures)

    with _dask_processes(tmp_path, ["--preload", "vsynth.synthesis.warm"]) as address:
        with connect(address, timeout_s=60) as runner:
            runner.client.wait_for_workers(2, timeout=120)
            assert set(runner.client.run(kernels_loaded).values()) == {2}
            data = np.arange(100_000, dtype=np.float64)
            ref = runner.put(data)
            assert len(runner.client.who_has([ref])[ref.key]) == 2
            assert run(runner.map(lambda i, a: float(a[i]), [3, 99_999], ref)) == [3.0, 99_999.0]
    # and no worker (a nanny and its worker process) outlives the cluster
    left = subprocess.run(["pgrep", "-f", address], capture_output=True, text=True).stdout.split()
    assert left == [], left


def test_cli_corpus_on_a_scheduler_address_is_byte_identical(scheduler_address, tmp_path):
    from distributed import Client

    from vsynth.speaker.generate import generate_corpus

    with Client(scheduler_address, timeout=60) as c:
        c.wait_for_workers(2, timeout=120)
    env = {**os.environ, "VSYNTH_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-m", "vsynth.cli", "corpus", "demo", "--sentences", "4", "--no-pca",
                          "-o", str(tmp_path / "cluster"), "--cluster", scheduler_address], capture_output=True,
                         text=True, env=env, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"Dask cluster {scheduler_address} (2 workers), dashboard" in out.stderr
    serial = run(generate_corpus(tmp_path / "serial", n_sentences=4))
    a, b = _files(serial), _files(tmp_path / "cluster")
    assert sorted(a) == sorted(b) and [k for k in a if a[k] != b[k]] == []


def _fake_flite(tmp_path: Path, monkeypatch) -> Path:
    """A ``flite`` first on PATH that runs the real one, noting how many of its copies run at that moment (it
    holds each run open for a while first, so that runs started together overlap); returns the log folder."""
    import shutil

    real = shutil.which("flite")
    if real is None:
        pytest.skip("flite is not installed")
    log = tmp_path / "flite-runs"
    log.mkdir()
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "flite"
    fake.write_text(f"""#!/bin/sh
touch "{log}/run.$$"
ls "{log}" | grep -c '^run\\.' >> "{log}/counts"
sleep 0.5
"{real}" "$@"
rc=$?
rm -f "{log}/run.$$"
exit $rc
""")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    from vsynth.speech import flite

    flite.installed_voices.cache_clear()
    return log


def _runs_at_once(log: Path) -> list[int]:
    counts = [int(x) for x in (log / "counts").read_text().split()]
    (log / "counts").unlink()
    return counts


def test_a_one_thread_worker_runs_one_speech_subprocess_at_a_time(tmp_path, monkeypatch):
    """In a process of its own, a batch's flite sentences run four at a time; in a Dask worker of one thread,
    one at a time (the worker uses the one core it is given), and the corpus is the same, byte for byte."""
    from vsynth.speaker.generate import generate_corpus

    log = _fake_flite(tmp_path, monkeypatch)
    voices = ("flite:slt", "flite:rms")
    serial = run(generate_corpus(tmp_path / "serial", n_sentences=4, chunk=4, voices=voices))
    assert max(_runs_at_once(log)) > 1  # the fake sees runs at once when there are
    with connect("local:1") as one:  # started after PATH changed: its worker runs the fake flite
        import shutil

        assert set(one.client.run(shutil.which, "flite").values()) == {str(tmp_path / "bin" / "flite")}
        parallel = run(generate_corpus(tmp_path / "cluster", n_sentences=4, chunk=4, voices=voices, runner=one))
    counts = _runs_at_once(log)
    assert len(counts) >= 4 and max(counts) == 1, counts  # every sentence spoken, never two at once
    a, b = _files(serial), _files(parallel)
    assert sorted(a) == sorted(b) and [k for k in a if a[k] != b[k]] == []
