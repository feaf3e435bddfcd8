"""The package's one in-memory memo for pure computations.

`memo(maxsize)` is `functools.lru_cache`, registered: `clear` empties every memo of the
package at once (a test that changes a data file, a notebook session that regenerates one)
and `info` reports each one's hits and size. A memoised function must be pure in its
hashable arguments (`Parameters` is a frozen dataclass). With ``copy=True`` every call
returns a copy of the stored value (a DataFrame, an array, a state-space model), so a
caller that changes its result changes nothing stored.

The scorecard's computations also persist on disk, across processes
(`quadmodel.scorecard.computations`, keyed by a fingerprint of the code and data): the
package's one other cache.
"""

from __future__ import annotations

import copy as _copy
import functools
from typing import Callable

import numpy as np
import pandas as pd

__all__ = ["memo", "clear", "info"]

_REGISTRY: dict[str, Callable] = {}


def _copied(value):
    if isinstance(value, (pd.DataFrame, pd.Series, np.ndarray)):
        return value.copy()
    return _copy.deepcopy(value)


def memo(maxsize: int | None = 16, *, copy: bool = False) -> Callable[[Callable], Callable]:
    """Decorator: memoise the function (least recently used beyond `maxsize` entries; None
    keeps all), registered for `clear` and `info`; ``copy=True`` returns a copy on every
    call."""
    def wrap(fn: Callable) -> Callable:
        stored = functools.lru_cache(maxsize=maxsize)(fn)
        if copy:
            @functools.wraps(fn)
            def memoised(*args, **kwargs):
                return _copied(stored(*args, **kwargs))
            memoised.cache_info = stored.cache_info
            memoised.cache_clear = stored.cache_clear
        else:
            memoised = stored
        _REGISTRY[f"{fn.__module__}.{fn.__qualname__}"] = memoised
        return memoised
    return wrap


def clear() -> None:
    """Empty every memo of the package."""
    for fn in _REGISTRY.values():
        fn.cache_clear()


def info() -> dict[str, tuple]:
    """Each memo's ``(hits, misses, maxsize, currsize)``, by qualified name."""
    return {name: fn.cache_info() for name, fn in sorted(_REGISTRY.items())}
