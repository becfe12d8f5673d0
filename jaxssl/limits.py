"""Memory estimates checked when a spec is loaded, so a huge count is refused before any
work starts (with the key and the estimate) instead of exhausting memory hours later.

The limit is ``$JAXSSL_MAX_BYTES`` if set, else half the machine's physical memory.
"""

from __future__ import annotations

import os

__all__ = ["memory_limit", "over_limit", "gib"]


def memory_limit() -> int:
    """Bytes a run may plan to hold: ``$JAXSSL_MAX_BYTES`` or half the physical memory."""
    env = os.environ.get("JAXSSL_MAX_BYTES")
    if env:
        try:
            return int(float(env))
        except ValueError as e:
            raise ValueError(f"JAXSSL_MAX_BYTES: expected a number of bytes, got {env!r}") from e
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):  # pragma: no cover - no sysconf
        return 8 << 30


def gib(nbytes: float) -> str:
    """``nbytes`` as a short GiB figure."""
    return f"{nbytes / 2**30:.3g} GiB"


def over_limit(nbytes: float, what: str) -> str | None:
    """The refusal text if ``nbytes`` (the estimate for ``what``) is over
    :func:`memory_limit`, else ``None``."""
    lim = memory_limit()
    if nbytes <= lim:
        return None
    return (f"{what} needs about {gib(nbytes)}, over the limit of {gib(lim)} (half the "
            f"memory; set JAXSSL_MAX_BYTES to change it)")
