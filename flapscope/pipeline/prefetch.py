"""Reading ahead: the next frames' bytes are fetched while the current one is measured.

Decoding and measuring a frame hold a core; reading one from a disk, a zip or an object
store mostly waits. :func:`prefetched` keeps up to ``depth`` reads in flight in threads, so
that a frame's bytes are there when its turn comes and memory holds at most ``depth + 1``
frames' bytes.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")

#: Reads in flight by default: enough to hide a read's latency behind one frame's measurement.
DEPTH = 2


def prefetched(
    items: Iterable[T], load: Callable[[T], R], *, depth: int = DEPTH
) -> Iterator[tuple[T, R | Exception]]:
    """Each item with what ``load`` returned for it, or the exception it raised, in order;
    up to ``depth`` loads run ahead in threads (``depth`` 0: each loaded when its turn comes)."""
    if depth < 1:
        for item in items:
            yield item, _call(load, item)
        return
    pending: deque[tuple[T, Future[R | Exception]]] = deque()
    with ThreadPoolExecutor(max_workers=depth, thread_name_prefix="prefetch") as pool:
        it = iter(items)
        try:
            for item in it:
                pending.append((item, pool.submit(_call, load, item)))
                if len(pending) > depth:
                    done, fut = pending.popleft()
                    yield done, fut.result()
            while pending:
                done, fut = pending.popleft()
                yield done, fut.result()
        finally:
            for _, fut in pending:  # the consumer stopped early: drop what it will not take
                fut.cancel()


def _call(load: Callable[[T], R], item: T) -> R | Exception:
    try:
        return load(item)
    except Exception as exc:  # handed to the consumer, in its turn
        return exc


__all__ = ["DEPTH", "prefetched"]
