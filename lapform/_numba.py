"""numba compilation with an on-disk cache, and a fallback when there is nowhere to cache.

numba looks for a cache directory when a function is decorated: ``NUMBA_CACHE_DIR`` if
set, else ``__pycache__`` beside the source if writable, else the user-wide cache
(``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``), so a read-only install caches in the
user's directory. When none is writable numba raises ``RuntimeError`` at decoration;
the kernels then still work, compiled in every process, with one warning.
"""

from __future__ import annotations

import warnings

from numba import njit

from .exceptions import LapformWarning

__all__: list[str] = []

_warned: set[str] = set()


def cached_jit(what: str):
    """A decorator: ``njit(cache=True)``, or uncached with one warning naming ``what``."""

    def decorate(fn):
        try:
            return njit(cache=True)(fn)
        except RuntimeError as err:
            if what not in _warned:
                _warned.add(what)
                warnings.warn(
                    f"numba cannot cache {what} ({err}); every process compiles them on "
                    f"first use (a few seconds). Set NUMBA_CACHE_DIR to a writable "
                    f"directory to keep the compiled code",
                    LapformWarning,
                    stacklevel=3,
                )
            return njit(fn)

    return decorate
