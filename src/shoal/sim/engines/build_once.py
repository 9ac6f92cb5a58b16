"""A value built on first use, once per process, whichever thread asks first.

The compiled kernels are built lazily (importing numba and compiling, or loading numba's
disk cache, takes seconds, and a run that never uses a kernel should not pay for it).
Two threads asking at once (the sweep's pipelined chunks, a user's thread pool) must get
the same kernel object and must not enter the build together: the build replaces
module globals by their compiled dispatchers, which is not safe to do twice at once.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")

__all__ = ["BuildOnce"]


class BuildOnce(Generic[T]):
    """Call ``build`` on the first :meth:`get`, under a lock; later calls return its value without locking.

    A build that raises leaves nothing behind: the next :meth:`get` tries again.

    Examples
    --------
    >>> calls = []
    >>> once = BuildOnce(lambda: calls.append(1) or len(calls))
    >>> once.get(), once.get(), calls
    (1, 1, [1])
    """

    def __init__(self, build: Callable[[], T]) -> None:
        self._build = build
        self._lock = threading.Lock()
        self._value: T | None = None

    def get(self) -> T:
        """The value, built now if no thread has built it yet."""
        value = self._value
        if value is None:
            with self._lock:
                if self._value is None:
                    self._value = self._build()
                value = self._value
        return value

    @property
    def built(self) -> bool:
        """Whether the value exists (without building it)."""
        return self._value is not None
