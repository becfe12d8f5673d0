"""The on-disk cache shared by every costly stage (RIR banks, sample banks,
trained auto-encoder parameters).

Entries live under ``cache_root()/<kind>/<key>`` where ``key`` is a hash of
everything the entry depends on. Writes go to a temporary file in the same
directory and are renamed into place (``os.replace`` is atomic on POSIX), so
an interrupted run never leaves a half-written entry and the next run
resumes from the entries that did land.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["cache_root", "hash_key", "file_digest", "entry_path", "atomic_write_bytes", "save_npz", "load_npz",
           "save_json", "load_json", "enable_compile_cache"]


def cache_root(cache_dir: str | os.PathLike | None = None) -> Path:
    """The cache directory: ``cache_dir`` if given, else ``$JAXSSL_CACHE``, else ``~/.cache/jaxssl``."""
    if cache_dir is not None:
        root = Path(cache_dir)
    elif os.environ.get("JAXSSL_CACHE"):
        root = Path(os.environ["JAXSSL_CACHE"])
    else:
        root = Path.home() / ".cache" / "jaxssl"
    root.mkdir(parents=True, exist_ok=True)
    return root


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
    d = cache_root(cache_dir) / kind
    d.mkdir(parents=True, exist_ok=True)
    return d / f"{key}{suffix}"


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same directory and rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def save_npz(path, **arrays) -> Path:
    """Atomically write a compressed ``.npz`` of ``arrays``."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def load_npz(path) -> dict[str, np.ndarray]:
    """Load an ``.npz`` written by :func:`save_npz` into a dict of arrays."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def save_json(path, obj) -> Path:
    """Atomically write ``obj`` as indented JSON."""
    return atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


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
            d = cache_root(cache_dir) / "xla"
            d.mkdir(parents=True, exist_ok=True)
            jax.config.update("jax_compilation_cache_dir", str(d))
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    except AttributeError:  # pragma: no cover - a jax without these options
        pass
