"""The hostile-input campaign's machinery: cases, the fixtures they start from, and a runner that judges
each case the way a user meets it.

A :class:`Case` is one ``vsynth`` command line run in its own folder (``setup`` writes the hostile files
there first).  :func:`run_case` runs it as a separate process, as a user would, under limits:

* an address-space limit (``RLIMIT_AS``, 3 GiB: about 1.5 GiB above what the heaviest valid run here
  maps) and a CPU-time limit (``RLIMIT_CPU``, the case's ``cpu``, 10 s unless the case describes real
  rendering work), so a hostile file that makes vsynth allocate or loop is a failed case, not a swapping
  or stuck machine; a wall-clock timeout (``WALL_S``, generous: the machine is shared) catches a process
  that blocks without using CPU (a FIFO);
* a new session, so ffmpeg or any other child left running is found and counted.

:func:`judge` then checks what the issue promises: exit 2 with exactly one ``vsynth: error:`` line (no
traceback, no library warning), or exit 0 with a valid output, as the case expects; never a signal or
crash; nothing written outside the declared outputs (no leftover temp files, no empty folders, nothing
replaced); peak memory within :data:`RSS_LIMIT_MB`.
"""

from __future__ import annotations

import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(os.environ.get("VSYNTH_FUZZ_TREE") or Path(__file__).resolve().parents[2])  # the vsynth under test
AS_LIMIT = 3 * 1024 ** 3
RSS_LIMIT_MB = 1600  # the heaviest valid run here peaks near 470 MB: + 1 GB and some
WALL_S = 120.0
LEFTOVER = re.compile(r"\.(tmp|partial|old)-\d+")
SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
_FORK = threading.Lock()  # preexec_fn runs between fork and exec: one fork at a time


@dataclass
class Case:
    """One hostile (or valid-but-odd) input and what vsynth must do with it.

    ``expect``: ``"error"`` (exit 2, one error line, containing ``needle`` when given), ``"ok"``
    (exit 0; ``outputs`` exist and ``check`` passes) or ``"either"`` (one of the two, each judged as
    such).  ``signal_at``: send SIGTERM that many seconds after launch (then exit 143 with one line, or 0
    if it finished first).  ``concurrent``: run that many copies at once (races).
    """

    cause: str
    name: str
    argv: list
    setup: Callable[[Path], None] | None = None
    expect: str = "error"
    needle: str | None = None
    outputs: tuple = ()
    check: Callable[[Path], str | None] | None = None
    cpu: float = 10.0
    signal_at: float | None = None
    mask_signals: bool = False
    concurrent: int = 1


@dataclass
class Outcome:
    case: Case
    held: bool
    reason: str
    rc: int | None = None
    stderr: str = ""
    cpu_s: float = 0.0
    maxrss_mb: float = 0.0
    wall_s: float = 0.0
    signalled: bool = False  # the SIGTERM was sent while the process ran
    sent_at: float | None = None  # when it was sent, seconds after launch (the harness can be late under load)


# ----------------------------------------------------------------------------- fixtures
@dataclass
class Fixtures:
    """What the cases start from: a tiny imported corpus, its model and a result, captures of each
    importer kind, one utterance's audio and labels.  Built once; cases copy what they change."""

    root: Path
    paths: dict = field(default_factory=dict)

    def __getattr__(self, name):
        try:
            return self.paths[name]
        except KeyError:
            raise AttributeError(name) from None


def vsynth_command() -> list[str]:
    script = Path(sys.executable).with_name("vsynth")
    return [str(script)] if script.exists() else [sys.executable, "-m", "vsynth.cli"]


def cli_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("NUMBA_NUM_THREADS", "1")
    return env


def _run_quiet(args, cwd) -> None:
    p = subprocess.run(vsynth_command() + [str(a) for a in args], cwd=cwd, env=cli_env(), capture_output=True,
                       text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"fixture command {args} failed: {p.stderr[-2000:]}")


def build_fixtures(root) -> Fixtures:
    """Write the fixtures into ``root`` (reused when already complete)."""
    from vsynth.corpus.importers.synthetic import write_fake_vocaset, write_meshes_capture, write_mocha_capture

    root = Path(root)
    fx = Fixtures(root)
    p = fx.paths
    p.update(cap=root / "cap", capobj=root / "capobj", capply=root / "capply", mocha=root / "mocha",
             voca=root / "voca", corpus=root / "corpus", model=root / "model.npz", result=root / "result.npz",
             wav=root / "cap" / "s1.wav", textgrid=root / "cap" / "s1.TextGrid", lab=root / "s1.lab",
             npy=root / "truth.npy", png=root / "photo.png")
    if (root / "complete").exists():
        return fx
    if root.exists():
        shutil.rmtree(root)
    root.mkdir(parents=True)
    write_meshes_capture(p["cap"], n_sentences=4, duration=1.5, fps=30.0, label_format="textgrid")
    write_meshes_capture(p["capobj"], n_sentences=2, duration=0.5, fps=30.0, layout="obj", label_format="htk")
    write_meshes_capture(p["capply"], n_sentences=2, duration=0.5, fps=30.0, layout="ply", label_format="csv")
    write_mocha_capture(p["mocha"], n_sentences=2, duration=1.0)
    write_fake_vocaset(p["voca"], n_sequences=2, duration=1.0)
    from vsynth.io.labels import read_labels, write_labels

    write_labels(p["lab"], read_labels(p["textgrid"]), format="htk")
    _run_quiet(["corpus", "import", "meshes", p["cap"], "-o", p["corpus"], "--fps", 30, "-q"], root)
    _run_quiet(["build", p["corpus"], "-o", p["model"], "--states", 20, "--components", 8, "--dims", 4, "-q"], root)
    _run_quiet(["synth", p["model"], p["wav"], "--phones", p["textgrid"], "-o", p["result"], "-q"], root)
    _run_quiet(["export", p["result"], "-f", "npy", "-o", p["npy"], "-q"], root)
    import numpy as np
    from PIL import Image

    Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(p["png"])
    (root / "complete").write_text("ok")
    return fx


# ----------------------------------------------------------------------------- running
def _limits(cpu: float, mask: bool):
    def pre():
        os.setsid()
        resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))
        soft = max(int(cpu), 1)
        resource.setrlimit(resource.RLIMIT_CPU, (soft, soft + 5))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        if mask:  # a launcher that blocks the signals until vsynth has its handlers (see test_fuzz_signals)
            signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)

    return pre


def snapshot(folder: Path) -> dict[str, tuple]:
    """``relative path -> (kind, size, mtime_ns)`` of everything under ``folder`` (links not followed)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for n in dirnames + filenames:
            full = os.path.join(dirpath, n)
            try:
                st = os.lstat(full)
            except OSError:
                continue
            kind = "d" if os.path.isdir(full) and not os.path.islink(full) else "f"
            out[os.path.relpath(full, folder)] = (kind, 0 if kind == "d" else st.st_size,
                                                  0 if kind == "d" else st.st_mtime_ns)
    return out


def _wait(p: subprocess.Popen, deadline: float, signal_at: float | None, t0: float):
    sent = False
    p.sent_at = None
    while True:
        pid, status, ru = os.wait4(p.pid, os.WNOHANG)
        if pid:
            p.returncode = os.waitstatus_to_exitcode(status)
            p.signalled = sent
            return ru, False
        now = time.monotonic()
        if signal_at is not None and not sent and now - t0 >= signal_at:
            os.kill(p.pid, signal.SIGTERM)
            sent, p.sent_at = True, now - t0
        if now > deadline:
            _kill_group(p.pid)
            pid, status, ru = os.wait4(p.pid, 0)
            p.returncode = os.waitstatus_to_exitcode(status)
            p.signalled = sent
            return ru, True
        time.sleep(0.002 if signal_at is not None and not sent else 0.02)


def _session(sid: int) -> list[int]:
    """Processes of session ``sid`` (the case's; its children keep it even in their own process group)."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != b"Z":
            out.append(int(d))
    return out


def _kill_group(sid: int) -> bool:
    """Kill what is left of a case's session; True if anything was."""
    left = _session(sid)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return bool(left)


def run_case(case: Case, work: Path, fx: Fixtures, index: int = 0) -> Outcome:
    """Set up ``case`` in a fresh folder under ``work``, run it, and judge it."""
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{index:04d}-{case.cause}-{case.name}")[:80]
    d = work / slug
    logs = work / "_logs"
    logs.mkdir(parents=True, exist_ok=True)
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    try:
        if case.setup is not None:
            case.setup(d)
    except Exception as exc:  # a generator bug, not a vsynth failure: report it as such
        return Outcome(case, False, f"setup failed: {type(exc).__name__}: {exc}")
    before, fx_before = snapshot(d), snapshot(fx.root)
    argv = vsynth_command() + [str(a) for a in case.argv]
    t0 = time.monotonic()
    procs = []
    for k in range(case.concurrent):
        err = open(logs / f"{slug}.{k}.err", "w+b")
        out = open(logs / f"{slug}.{k}.out", "w+b")
        with _FORK:
            p = subprocess.Popen(argv, cwd=d, env=cli_env(), stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                 preexec_fn=_limits(case.cpu, case.mask_signals))
        procs.append((p, err, out))
    results = []
    for p, err, out in procs:
        ru, timed_out = _wait(p, t0 + WALL_S, case.signal_at, t0)
        orphan = _kill_group(p.pid)
        err.seek(0)
        out.seek(0)
        results.append((p.returncode, err.read().decode("utf-8", "replace"), out.read().decode("utf-8", "replace"),
                        ru, timed_out, orphan))
        err.close()
        out.close()
    wall = time.monotonic() - t0
    outcome = judge(case, d, results, before, snapshot(d), fx_before != snapshot(fx.root))
    outcome.wall_s = wall
    outcome.signalled = getattr(procs[0][0], "signalled", False)
    outcome.sent_at = getattr(procs[0][0], "sent_at", None)
    return outcome


# ----------------------------------------------------------------------------- judging
def _error_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[")]


def _one_process(case: Case, rc: int, err: str, ru, timed_out: bool, orphan: bool) -> str | None:
    """The reason this process's run breaks a promise, or None."""
    if timed_out:
        return f"hung: still running after {WALL_S:.0f} s"
    if rc is not None and rc < 0:
        sig = signal.Signals(-rc).name
        if -rc == signal.SIGXCPU or (-rc == signal.SIGKILL and ru.ru_utime + ru.ru_stime >= case.cpu):
            return f"used more than {case.cpu:g} s of CPU (killed by {sig})"
        return f"killed by {sig}"
    if orphan:
        return "left a child process running"
    if "Traceback" in err:
        return "traceback: " + err.strip().splitlines()[-1][:200]
    if "out of memory" in err or "MemoryError" in err:
        return "tried to allocate beyond the 3 GiB address-space limit"
    if ru.ru_maxrss / 1024 > RSS_LIMIT_MB:
        return f"peak memory {ru.ru_maxrss / 1024:.0f} MB"
    lines = _error_lines(err)
    stray = [ln for ln in lines if not ln.startswith(("vsynth: ", "note: "))]
    if case.signal_at is not None:
        if rc == 0:
            return None
        if rc != 128 + signal.SIGTERM:
            return f"exit {rc} after SIGTERM (expected 143): {' | '.join(lines)[:200]}"
        if len(lines) != 1 or lines[0] != "vsynth: terminated (SIGTERM)":
            return f"{len(lines)} stderr lines after SIGTERM: {' | '.join(lines)[:200]}"
        return None
    errors = [ln for ln in lines if ln.startswith("vsynth: error:")]
    if rc == 2:
        if case.expect == "ok":
            return "refused a valid input: " + (errors[0] if errors else " | ".join(lines))[:300]
        if len(errors) != 1 or stray or lines[-1] != errors[0]:
            return f"{len(lines)} stderr lines for one error: {' | '.join(lines)[:300]}"
        if len(errors[0]) > 2000:
            return f"an error line of {len(errors[0])} characters"
        if case.needle and case.needle not in errors[0]:
            return f"error does not name {case.needle!r}: {errors[0][:300]}"
        return None
    if rc == 0:
        if case.expect == "error":
            return "accepted a hostile input (exit 0)"
        if errors or stray:
            return f"exit 0 with stray stderr lines: {' | '.join(lines)[:300]}"
        return None
    return f"exit {rc}: {' | '.join(lines)[:300]}"


def judge(case: Case, d: Path, results: list, before: dict, after: dict, fixtures_changed: bool) -> Outcome:
    rc, err = results[0][0], results[0][1]
    ru = results[0][3]
    out = Outcome(case, True, "", rc, err, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024)
    reasons = [r for r in (_one_process(case, *res[:1], res[1], res[3], res[4], res[5]) for res in results) if r]
    ok_runs = [res for res in results if res[0] == 0]
    if case.concurrent > 1 and len(ok_runs) > 1:
        reasons.append(f"{len(ok_runs)} concurrent runs all exited 0 (one must refuse the output)")
    new = sorted(set(after) - set(before))
    leftovers = [n for n in new if LEFTOVER.search(n)]
    if leftovers:
        reasons.append(f"left temporary files: {', '.join(leftovers[:3])}")
    allowed = set()
    if ok_runs:
        for o in case.outputs:  # "name?": may be written
            allowed.add(os.path.normpath(o.rstrip("?")))
    def inside(n):
        return any(n == a or n.startswith(a + os.sep) for a in allowed)
    stray = [n for n in new if not inside(n) and not LEFTOVER.search(n)]
    if stray:
        reasons.append(f"wrote {', '.join(stray[:3])}" + (" (outside its output)" if ok_runs else " (and failed)"))
    changed = [n for n in before if n in after and after[n] != before[n] and before[n][0] == "f" and not inside(n)]
    gone = [n for n in before if n not in after and not inside(n)]
    if changed or gone:
        reasons.append(f"changed or removed {', '.join((changed + gone)[:3])}")
    if fixtures_changed:
        reasons.append("changed the fixtures (wrote outside its folder)")
    if not reasons and ok_runs and case.signal_at is None:
        missing = [o for o in case.outputs if not (d / o).exists() and not o.endswith("?")]
        if case.expect != "error" and missing and case.concurrent == 1:
            reasons.append(f"exit 0 but no {', '.join(missing)}")
        elif case.check is not None:
            try:
                why = case.check(d)
            except Exception as exc:
                why = f"output check raised {type(exc).__name__}: {exc}"
            if why:
                reasons.append(why)
    out.held = not reasons
    out.reason = "; ".join(reasons)
    return out


def run_cases(cases: list[Case], work: Path, fx: Fixtures, *, jobs: int = 2, progress=None) -> list[Outcome]:
    """Run cases ``jobs`` at a time (threads waiting on processes); outcomes in case order."""
    from concurrent.futures import ThreadPoolExecutor

    work.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(run_case, c, work, fx, i) for i, c in enumerate(cases)]
        outcomes = []
        for f in futures:
            outcomes.append(f.result())
            if progress is not None:
                progress(outcomes[-1])
    return outcomes
