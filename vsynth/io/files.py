"""Atomic file and directory writes (the ``.npy`` / ``.npz`` writers on top of them: :mod:`vsynth.io.npfiles`).

Nothing vsynth writes is ever left half-written: files go to a temporary name in the same
directory and are renamed into place; directories are built beside their target and renamed
when complete.  An existing target is replaced only when the caller says ``force``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
from pathlib import Path

import numpy as np

from vsynth.errors import VSynthError

__all__ = ["read_rows", "mapped_file", "os_error", "check_output_path", "rename_noreplace", "file_lock", "atomic_file",
           "atomic_write_bytes", "atomic_write_text", "make_parent", "remove_created", "atomic_write_json",
           "atomic_save_npy", "atomic_directory", "stale_temporaries"]


def mapped_file(X: np.ndarray) -> tuple[str, int, int] | None:
    """``(file name, offset of row 0 in bytes, bytes a row)`` when ``X`` is a whole-file ``np.memmap`` (or a
    reshape of one) whose rows can be read with ordinary file reads; None otherwise (in memory)."""
    mm = X
    while isinstance(mm, np.memmap) and isinstance(mm.base, np.memmap):
        mm = mm.base
    plain = (isinstance(X, np.memmap) and isinstance(mm, np.memmap) and getattr(mm, "filename", None)
             and X.flags.c_contiguous and mm.flags.c_contiguous and X.size == mm.size
             and X.__array_interface__["data"][0] == mm.__array_interface__["data"][0])
    if not plain:
        return None
    return mm.filename, int(mm.offset), X.dtype.itemsize * int(np.prod(X.shape[1:], dtype=np.int64))


def read_rows(X: np.ndarray, start: int, stop: int, *, out: np.ndarray | None = None) -> np.ndarray:
    """Rows ``X[start:stop]`` (a new array for memory-mapped files, a view otherwise).

    For a whole-file ``np.memmap`` (or a reshape of one) the rows are read with ordinary file
    reads instead of through the mapping, so scanning a corpus of hours does not leave gigabytes
    of mapped pages resident in the process (they stay in the OS page cache instead).  ``out``: for such a
    file, read into ``out[:stop - start]`` (a C-contiguous array of ``X``'s dtype and row shape, at least that
    many rows) and return that, instead of a new array (a scan that reuses one buffer touches its memory once).
    """
    where = mapped_file(X)
    if where is None:
        return np.asarray(X[start:stop])  # in memory already: a view, callers only read
    name, offset, row = where
    stop = min(stop, X.shape[0])
    rows = max(stop - start, 0)
    if out is None:
        out = np.empty((rows,) + X.shape[1:], X.dtype)
    else:
        if out.dtype != X.dtype or out.shape[1:] != X.shape[1:] or len(out) < rows or not out.flags.c_contiguous:
            raise ValueError(f"out {out.shape} {out.dtype} cannot hold rows {start}-{stop} of {X.shape} {X.dtype}")
        out = out[:rows]
    with open(name, "rb", buffering=0) as f:
        f.seek(offset + start * row)
        view = memoryview(out).cast("B")
        got = 0
        while got < len(view):  # an unbuffered read may return less than asked
            k = f.readinto(view[got:])
            if not k:
                raise EOFError(f"{name} ends before row {stop}")
            got += k
    return out


_HINTS = {
    errno.ENOSPC: "the disk is full", errno.EROFS: "the file system is read-only",
    errno.EACCES: "permission denied", errno.EPERM: "operation not permitted",
    errno.EEXIST: "already exists", errno.EISDIR: "is a directory", errno.ENOTDIR: "a parent is not a directory",
    errno.EDQUOT: "the disk quota is exceeded", errno.ENAMETOOLONG: "the name is too long",
    errno.ENOENT: "no such file or directory",
}


def os_error(exc: OSError, path=None, *, action: str = "cannot write", error=VSynthError) -> VSynthError:
    """The one-line :class:`VSynthError` for an OS failure (``ENOSPC``, ``EROFS``, ``EACCES`` ...).

    Parameters
    ----------
    exc : OSError
    path : path-like, optional
        The path the user named (default: the one in ``exc``).
    action : str
        What was being done (``"cannot write"``, ``"cannot read"``).
    error : type
        The :class:`VSynthError` subclass to return.
    """
    where = path if path is not None else (exc.filename or None)
    reason = _HINTS.get(exc.errno) or exc.strerror
    if not reason:  # numpy's "N requested and 0 written" carries no errno: look at the disk itself
        try:
            full = where is not None and os.statvfs(Path(where).parent).f_bavail == 0
        except OSError:
            full = False
        reason = _HINTS[errno.ENOSPC] if full else (str(exc) or type(exc).__name__)
    err = error(f"{action}: {reason}", path=where)
    err.errno = exc.errno  # so an outer writer can re-attribute it to the output the user named
    return err


def _renameat2():
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _renameat2()


def rename_noreplace(src, dst) -> None:
    """Rename ``src`` to ``dst``, failing with ``FileExistsError`` if ``dst`` exists (atomically).

    Uses Linux ``renameat2(RENAME_NOREPLACE)``; elsewhere (or on file systems without it) a
    hard link then unlink for files, and a checked rename for directories.
    """
    import ctypes

    src, dst = os.fsencode(src), os.fsencode(dst)
    if _RENAMEAT2 is not None:
        if _RENAMEAT2(-100, src, -100, dst, 1) == 0:  # AT_FDCWD, RENAME_NOREPLACE
            return
        err = ctypes.get_errno()
        if err not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
            raise OSError(err, os.strerror(err), os.fsdecode(dst))
    if os.path.isdir(src):
        if os.path.lexists(dst):
            raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), os.fsdecode(dst))
        os.rename(src, dst)
    else:
        os.link(src, dst)
        os.unlink(src)


@contextlib.contextmanager
def file_lock(path, *, error=VSynthError):
    """Hold an exclusive ``flock`` on the lock file ``path`` for the block; remove it afterwards.

    Used per cache key, so two processes filling the same cache entry take turns instead of
    both generating it (the second then finds the first's result).  The lock file is deleted
    while still held; a waiter that then gets the lock on the deleted file notices (its inode
    is no longer the path's) and tries again, so deleting it is safe.
    """
    import fcntl

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise os_error(exc, path, action="cannot create the lock file", error=error) from None
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise os_error(exc, path, action="cannot create the lock file", error=error) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            try:
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
        except BaseException:
            os.close(fd)
            raise
        if same:
            break
        os.close(fd)  # the holder deleted it meanwhile: lock the new one
    try:
        yield path
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)  # closing releases the lock


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def stale_temporaries(folder, names) -> list[Path]:
    """The temporary files that writers of ``folder/NAME`` (each of ``names``) through :func:`atomic_file` left
    behind because they were killed (a process killed outright cannot remove its own), from one listing of the
    folder; only the caller knows that no writer is alive."""
    prefixes = {_tmp_name(Path(folder) / n).name.rsplit("-", 1)[0] + "-" for n in names}  # the pid follows
    found = []
    for p in Path(folder).iterdir():
        head, sep, pid = p.name.rpartition(".tmp-")
        if sep and head + sep in prefixes and pid.isdigit():
            found.append(p)
    return sorted(found)


def _exists_error(error, path):
    return error("already exists (it appeared while this command ran); pass --force to overwrite it", path=path)


def _check_target(path: Path, error) -> None:
    if path.is_dir():
        raise error("is a directory; give a file name (a directory is never replaced by a file)", path=path)


def move_into_place(tmp, path, *, force: bool, error=VSynthError) -> None:
    """Rename the finished ``tmp`` to ``path``: over it with ``force``, else only while ``path``
    does not exist (another writer got there first: ``error``, and ``path`` is left untouched)."""
    from vsynth.jobs import committed

    if force:
        os.replace(tmp, path)
    else:
        try:
            rename_noreplace(tmp, path)
        except FileExistsError:
            raise _exists_error(error, path) from None
    committed(path)


@contextlib.contextmanager
def atomic_file(path, *, suffix: str = "", force: bool = True, error=VSynthError, parents: bool = False):
    """Yield a temporary path beside ``path``; rename it over ``path`` when the block succeeds,
    remove it whatever happens (also on ``KeyboardInterrupt`` / SIGTERM).

    ``parents``: create missing parent folders, and remove them again if the block fails.  ``suffix`` keeps
    writers that go by the extension happy.  With ``force=False`` a ``path`` that exists when the
    rename happens (another writer got there first) is left untouched and the call raises.  OS
    failures (disk full, read-only, permissions) become one ``error`` line naming ``path``.
    """
    from vsynth.jobs import uninterrupted

    path = Path(path)
    tmp = _tmp_name(path)
    tmp = tmp.with_name(tmp.name + suffix)
    created: list[Path] = []
    ok = False
    try:
        _check_target(path, error)
        if parents:
            created = make_parent(path, error=error)
        yield tmp
        with uninterrupted():
            move_into_place(tmp, path, force=force, error=error)
            ok = True
    except OSError as exc:
        raise os_error(exc, path, error=error) from None
    except VSynthError as exc:
        if getattr(exc, "errno", None) is None:
            raise
        raise os_error(OSError(exc.errno, exc.message), path, error=error) from None  # name the real output
    finally:
        with uninterrupted():
            _remove(tmp)
            if not ok:
                remove_created(created)


def _remove(tmp: Path) -> None:
    with contextlib.suppress(OSError):
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)
        elif os.path.lexists(tmp):
            tmp.unlink()


def remove_created(folders: list[Path]) -> None:
    """Remove the folders :func:`make_parent` created (deepest first), where they are still empty."""
    for d in reversed(folders):
        try:
            d.rmdir()
        except OSError:
            break


def atomic_write_bytes(path, data: bytes, *, force: bool = True) -> None:
    with atomic_file(path, force=force) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path, text: str, *, force: bool = True) -> None:
    with atomic_file(path, force=force) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_json(path, obj, *, force: bool = True) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, ensure_ascii=False) + "\n", force=force)


def atomic_save_npy(path, array: np.ndarray, *, force: bool = True) -> None:
    with atomic_file(path, force=force) as tmp, open(tmp, "wb") as f:
        np.save(f, array, allow_pickle=False)


def make_parent(path, *, error=VSynthError) -> list[Path]:
    """Create ``path``'s missing parent folders; a file in the way or a read-only disk is one clear
    line.  Returns the folders it created (outermost first), for :func:`remove_created` on failure."""
    path = Path(path)
    missing = []
    parent = path.parent
    while not os.path.lexists(parent) and parent != parent.parent:
        missing.append(parent)
        parent = parent.parent
    missing.reverse()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise error("cannot create the output: a parent is a file, not a directory", path=path) from None
    except OSError as exc:
        remove_created(missing)
        raise os_error(exc, path, action="cannot create the output folder", error=error) from None
    if not path.parent.is_dir():
        raise error("cannot create the output: a parent is a file, not a directory", path=path)
    return missing


def check_output_path(path, *, directory: bool = False, error=VSynthError) -> Path:
    """Refuse, before any work, an output whose parent is a file or that is a directory when a
    file is wanted (``directory=False``); nothing is created."""
    path = Path(path)
    if not directory and path.is_dir():
        raise error("is a directory; give a file name (a directory is never replaced by a file)", path=path)
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise error(f"cannot create the output: {parent} is a file, not a directory", path=path)
    return path


@contextlib.contextmanager
def atomic_directory(target, *, force: bool = False, error=VSynthError):
    """Build a directory beside ``target`` and move it into place only if the block succeeds.

    Yields the temporary directory to write into.  On any exception (including
    ``KeyboardInterrupt``, SIGTERM/SIGHUP in the CLI, and cancellation) it is removed, with any
    parent folders this call created, and ``target`` is untouched.  Without ``force``, a ``target``
    that appeared while the block ran (a second writer) is not replaced: the call raises and the first
    writer's output stays.
    """
    from vsynth.jobs import uninterrupted

    target = Path(target)
    if os.path.lexists(target) and not force:
        raise error("already exists; pass force=True (--force) to overwrite it", path=target)
    created = make_parent(target, error=error)
    tmp = target.with_name(f".{target.name}.partial-{os.getpid()}")
    ok = False
    try:
        try:
            if tmp.exists():
                shutil.rmtree(tmp)
            tmp.mkdir()
        except OSError as exc:
            raise os_error(exc, target, error=error) from None
        try:
            yield tmp
        except OSError as exc:
            raise os_error(exc, target, error=error) from None
        except VSynthError as exc:
            if getattr(exc, "errno", None) is not None:
                raise os_error(OSError(exc.errno, exc.message), target, error=error) from None
            raise
        with uninterrupted():
            _move_directory(tmp, target, force=force, error=error)
            ok = True
    finally:
        with uninterrupted():
            shutil.rmtree(tmp, ignore_errors=True)
            if not ok:
                remove_created(created)


def _move_directory(tmp: Path, target: Path, *, force: bool, error) -> None:
    from vsynth.jobs import committed

    try:
        if not force:
            try:
                rename_noreplace(tmp, target)
            except FileExistsError:
                raise _exists_error(error, target) from None
            committed(target)
            return
        old = None
        if os.path.lexists(target):
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            os.replace(target, old)
        os.replace(tmp, target)
        committed(target)
        if old is not None:
            if old.is_dir() and not old.is_symlink():
                shutil.rmtree(old, ignore_errors=True)
            else:
                old.unlink()
    except OSError as exc:
        raise os_error(exc, target, error=error) from None
