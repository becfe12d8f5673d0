"""The on-disk cache shared by every costly stage (RIR banks, sample banks,
trained auto-encoder parameters).

Entries live under ``cache_root()/<kind>/<key>`` where ``key`` is a hash of
everything the entry depends on. Writes go to a temporary file in the same
directory and are renamed into place (``os.replace`` is atomic on POSIX), so
an interrupted run never leaves a half-written entry and the next run
resumes from the entries that did land; temporaries left by a killed process
(older than :data:`STALE_TMP_S`) are removed when their directory is opened.

Each ``.npz`` written by :func:`save_npz` carries its key (the file name) and a
SHA-256 checksum of its arrays. :func:`load_npz` raises :class:`CacheEntryError`
(naming the file and why) for an unreadable, truncated, altered or misplaced
entry; :func:`cached_npz` warns with the path, removes the entry and returns
``None`` so the caller rebuilds it.

A write the disk refuses (full, read-only, no permission) raises :class:`DiskError`
naming the path; :func:`atomic_write_set` writes several files (a run's outputs) as one
set: all of them or, on an error, none; :func:`save_figure` writes a matplotlib figure the
same way (a kill mid-write never leaves a truncated PNG/PDF under the final name).

Several processes may share one cache: :func:`entry_lock` (an advisory ``fcntl.flock`` on
``<entry>.lock``) is taken around "check the cache -> build -> write" of a costly entry, so
a second writer waits for the first and then reads its entry instead of building it again.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import functools
import hashlib
import io
import json
import os
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

__all__ = ["cache_root", "hash_key", "file_digest", "entry_path", "atomic_write_bytes",
           "save_npz", "load_npz", "cached_npz", "entry_ok", "arrays_checksum",
           "sweep_stale_tmp", "CacheEntryError", "STALE_TMP_S", "save_json", "load_json",
           "enable_compile_cache", "DiskError", "disk_error", "atomic_write_set", "json_bytes",
           "entry_lock", "LockTimeout", "LOCK_TIMEOUT_S", "save_figure"]

#: Age (s) after which a ``*.tmp`` file in a cache directory is a killed writer's leftover.
STALE_TMP_S = 3600.0
#: Seconds :func:`entry_lock` waits by default for another process building the same entry.
LOCK_TIMEOUT_S = 3600.0
#: The member of a ``save_npz`` file holding ``{"key", "sha256"}``.
_ENTRY = "__entry__"


class CacheEntryError(ValueError):
    """A cache file that is unreadable, truncated, altered or not the entry it is named as."""


class DiskError(OSError):
    """A write refused by the disk (no space, read-only, no permission); the message names
    the path and what to do (``errno`` is the original error's)."""

    def __str__(self):
        return str(self.strerror)


class LockTimeout(TimeoutError):
    """:func:`entry_lock` waited its ``timeout_s`` for a lock another process still holds."""


_DISK_WHY = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "the disk quota is exceeded",
    errno.EROFS: "the file system is read-only",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
}


def disk_error(e: OSError, path, doing: str = "cannot write") -> OSError:
    """``e`` as a :class:`DiskError` naming ``path`` and what failed (``doing``), for the
    errors of a full, read-only or forbidden disk; other errors are returned unchanged."""
    if isinstance(e, DiskError) or e.errno not in _DISK_WHY:
        return e
    hint = ("free some space or write elsewhere" if e.errno in (errno.ENOSPC, errno.EDQUOT)
            else "choose a writable folder")
    return DiskError(e.errno, f"{path}: {doing}: {_DISK_WHY[e.errno]} ({hint}: "
                              f"--cache-dir / $JAXSSL_CACHE for the cache, --out for a run)")


def _mkdir(d: Path, what: str) -> Path:
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise disk_error(e, d, f"cannot create {what}") from e
    return d


def cache_root(cache_dir: str | os.PathLike | None = None) -> Path:
    """The cache directory: ``cache_dir`` if given, else ``$JAXSSL_CACHE``, else ``~/.cache/jaxssl``."""
    if cache_dir is not None:
        root = Path(cache_dir)
    elif os.environ.get("JAXSSL_CACHE"):
        root = Path(os.environ["JAXSSL_CACHE"])
    else:
        root = Path.home() / ".cache" / "jaxssl"
    return _mkdir(root, "the cache directory")


def _canonical(obj):
    """A JSON-serialisable canonical form of ``obj`` (dataclasses, arrays, paths, tuples)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"__dc__": type(obj).__name__,
                **{f.name: _canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, np.ndarray) or hasattr(obj, "__array__") and not isinstance(obj, (str, bytes)):
        a = np.ascontiguousarray(np.asarray(obj))
        return {"__nd__": hashlib.sha256(a.tobytes()).hexdigest(), "dtype": str(a.dtype),
                "shape": list(a.shape)}
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, float):
        return repr(obj)  # exact round-trip text of the float
    if obj is None or isinstance(obj, (str, int, bool)):
        return obj
    raise TypeError(f"cannot hash object of type {type(obj).__name__} for a cache key")


def hash_key(*parts, length: int = 20) -> str:
    """A stable hex hash of ``parts`` (dataclasses, dicts, arrays, scalars)."""
    text = json.dumps(_canonical(list(parts)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:length]


@functools.lru_cache(maxsize=4096)
def _digest_of(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_digest(path) -> str:
    """SHA-256 hex digest of a file's bytes, reused while its path, size and mtime stay the
    same (so keying a cache entry on a folder of inputs reads each file once per process)."""
    p = Path(path).resolve()
    st = p.stat()
    return _digest_of(str(p), st.st_size, st.st_mtime_ns)


def entry_path(kind: str, key: str, suffix: str, cache_dir=None) -> Path:
    """Path of the cache entry ``<root>/<kind>/<key><suffix>`` (directory created)."""
    d = _mkdir(cache_root(cache_dir) / kind, "a cache directory")
    if str(d) not in _SWEPT:
        _SWEPT.add(str(d))
        sweep_stale_tmp(d)
    return d / f"{key}{suffix}"


_SWEPT: set = set()


def sweep_stale_tmp(directory, max_age_s: float = STALE_TMP_S) -> list[Path]:
    """Remove the ``*.tmp`` files in ``directory`` older than ``max_age_s`` (what a writer
    killed mid-write leaves); returns the removed paths."""
    now, gone = time.time(), []
    for p in Path(directory).glob("*.tmp"):
        with contextlib.suppress(OSError):
            if now - p.stat().st_mtime > max_age_s:
                p.unlink()
                gone.append(p)
    return gone


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same directory and rename.

    Raises:
      DiskError: naming ``path``, when the disk is full, read-only or forbidden (no
        temporary file is left behind)."""
    return atomic_write_set({path: data})[0]


def atomic_write_set(files: dict) -> list[Path]:
    """Write ``{path: bytes}`` as one set: each file to a temporary in its directory
    (flushed to disk), and only when every one is written are they renamed into place.
    If any write fails, the temporaries are removed and no file of the set changes (a full
    disk never leaves half of a run's outputs updated).

    Returns:
      the paths, in order. Raises :class:`DiskError` (naming the path) for a full,
      read-only or forbidden disk.
    """
    done: list[tuple[str, Path]] = []
    path, renamed = None, 0
    try:
        for path, data in files.items():
            path = Path(path)
            _mkdir(path.parent, "a folder")
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            done.append((tmp, path))
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        for tmp, path in done:
            os.replace(tmp, path)
            renamed += 1
    except BaseException as e:
        for tmp, _ in done[renamed:]:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        if isinstance(e, OSError):
            raise disk_error(e, path) from e
        raise
    return [p for _, p in done]


def _try_lock(lock: Path):
    """An fd holding the exclusive flock of the file now at ``lock``, or None if another
    open file holds it. A lock file the previous holder removed after we opened it is not
    the one at ``lock`` any more: then we reopen (so two holders are never possible)."""
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise disk_error(e, lock, "cannot create the lock file") from e
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        st, now = os.fstat(fd), os.stat(lock)
        if (st.st_dev, st.st_ino) == (now.st_dev, now.st_ino):
            return fd
    except (BlockingIOError, FileNotFoundError):
        pass
    except OSError:
        os.close(fd)
        raise
    os.close(fd)
    return None


@contextlib.contextmanager
def entry_lock(path, timeout_s: float | None = LOCK_TIMEOUT_S, poll_s: float = 0.05):
    """Hold the exclusive advisory lock ``<path>.lock`` of the cache entry ``path``.

    Take it around "check the cache -> build -> write the entry": a second process (or
    thread) building the same entry waits here, then finds the first one's entry. It is an
    ``fcntl.flock`` on an open file, so it is released when the holder exits or is killed
    (a ``kill -9`` never leaves a stale lock); the lock file is removed on release.

    Args:
      path: the entry (it need not exist).
      timeout_s: seconds to wait for another holder (0: try once; None: no limit).
      poll_s: seconds between tries (grows to 10x while waiting).

    Yields:
      the lock file's ``Path``.

    Raises:
      LockTimeout: naming the lock file, if it is still held after ``timeout_s``.
      DiskError: naming the lock file, if it cannot be created (read-only or full cache).

    On a file system without ``flock`` (``ENOLCK`` / ``EOPNOTSUPP``) it warns and yields
    without a lock (writes stay atomic; only the shared work is lost).
    """
    lock = Path(f"{path}.lock")
    _mkdir(lock.parent, "a cache directory")
    start, wait = time.monotonic(), float(poll_s)
    while True:
        try:
            fd = _try_lock(lock)
        except OSError as e:
            if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP):
                raise
            warnings.warn(f"{lock}: this file system has no file locks ({e.strerror}); "
                          f"building without one", stacklevel=3)
            fd = -1
        if fd is not None:
            break
        waited = time.monotonic() - start
        if timeout_s is not None and waited >= float(timeout_s):
            raise LockTimeout(f"{lock}: still locked after {waited:.1f} s (timeout_s = "
                              f"{timeout_s}) by another process building the same cache "
                              f"entry; wait for it to finish, or stop it")
        time.sleep(wait if timeout_s is None else min(wait, max(float(timeout_s) - waited, 0)))
        wait = min(wait * 1.5, 10 * float(poll_s))
    try:
        yield lock
    finally:
        if fd >= 0:
            with contextlib.suppress(OSError):
                os.unlink(lock)  # before the unlock: a waiter that opened it sees it gone
            os.close(fd)


def save_figure(fig, path, **savefig_kw) -> Path:
    """``fig.savefig`` to ``path`` atomically: rendered in memory, then written by
    :func:`atomic_write_bytes` (a temporary file in the same folder, renamed into place).
    A failing ``savefig`` or write leaves whatever was at ``path`` untouched.

    Args:
      fig: a ``matplotlib.figure.Figure``.
      path: the output file; its suffix (``.png``, ``.pdf``, ``.svg``, ...) is the format
        unless ``format=`` is given (no suffix: matplotlib's ``savefig.format``).
      savefig_kw: passed to ``fig.savefig`` (``dpi``, ``bbox_inches``, ...).

    Returns:
      the path. Raises :class:`DiskError` (naming it) for a full or read-only disk.
    """
    path = Path(path)
    fmt = savefig_kw.pop("format", None) or path.suffix.lstrip(".").lower() or None
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, **savefig_kw)
    return atomic_write_bytes(path, buf.getvalue())


def arrays_checksum(arrays: dict) -> str:
    """SHA-256 hex digest of named arrays (names, dtypes, shapes and bytes, in name order)."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(np.asarray(arrays[k]))
        h.update(json.dumps([k, a.dtype.str, list(a.shape)]).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _entry_key(path) -> str:
    return Path(path).name.split(".npz")[0]


def save_npz(path, **arrays) -> Path:
    """Atomically write a compressed ``.npz`` of ``arrays`` with its key (the file name
    without ``.npz``) and their checksum."""
    if _ENTRY in arrays:
        raise ValueError(f"save_npz: {_ENTRY!r} is a reserved array name")
    meta = json.dumps({"key": _entry_key(path), "sha256": arrays_checksum(arrays)})
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays, **{_ENTRY: np.asarray(meta)})
    return atomic_write_bytes(path, buf.getvalue())


def load_npz(path) -> dict[str, np.ndarray]:
    """Load an ``.npz`` (from :func:`save_npz` or any writer) into a dict of arrays.

    Every member is read (so the zip CRCs are checked); a :func:`save_npz` entry's key and
    checksum must match. Raises :class:`CacheEntryError` naming ``path`` and why."""
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except Exception as e:  # BadZipFile, zlib.error, EOFError, pickled-data ValueError, ...
        raise CacheEntryError(f"{path}: unreadable cache entry ({type(e).__name__}: {e})") \
            from e
    if _ENTRY in out:
        try:
            meta = json.loads(str(out.pop(_ENTRY)))
            key, digest = meta["key"], meta["sha256"]
        except (ValueError, KeyError, TypeError) as e:
            raise CacheEntryError(f"{path}: unreadable entry record ({e})") from e
        if key != _entry_key(path):
            raise CacheEntryError(f"{path}: holds the entry {key!r}, not "
                                  f"{_entry_key(path)!r} (a file copied over another)")
        if arrays_checksum(out) != digest:
            raise CacheEntryError(f"{path}: checksum mismatch (the arrays were altered)")
    return out


def cached_npz(path) -> dict[str, np.ndarray] | None:
    """:func:`load_npz` of a cache entry, or ``None`` if it is absent or bad (then warned
    with the path and removed, so the caller rebuilds it; a bad entry is never returned)."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return load_npz(path)
    except CacheEntryError as e:
        warnings.warn(f"{e}; removing it and rebuilding", stacklevel=2)
        with contextlib.suppress(OSError):
            path.unlink()
        return None


def entry_ok(path) -> bool:
    """Whether ``path`` is a good cache entry (a bad one is warned about and removed)."""
    return cached_npz(path) is not None


def json_bytes(obj) -> bytes:
    """``obj`` as indented JSON text (sorted keys), the bytes :func:`save_json` writes."""
    return (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode()


def save_json(path, obj) -> Path:
    """Atomically write ``obj`` as indented JSON."""
    return atomic_write_bytes(path, json_bytes(obj))


def load_json(path):
    with open(path) as f:
        return json.load(f)


def enable_compile_cache(cache_dir=None) -> None:
    """Use JAX's persistent compilation cache in ``<cache root>/xla`` (unless one is set),
    so programs (RIR kernels per wall count, episodes per arm) compile once across processes
    and runs."""
    import jax

    try:
        if not jax.config.jax_compilation_cache_dir:
            d = _mkdir(cache_root(cache_dir) / "xla", "the compile cache")
            jax.config.update("jax_compilation_cache_dir", str(d))
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    except AttributeError:  # pragma: no cover - a jax without these options
        pass
