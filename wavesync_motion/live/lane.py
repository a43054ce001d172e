"""The planning lane: one worker thread that runs the service's planning jobs, off the event loop.

Planning is CPU-bound and not made for concurrent threads (the pipeline's memos and
:func:`~wavesync_motion._parallel.fork_map`'s forked workers share process state), so
every planning job of ``wavesync serve`` runs on one :class:`PlanLane`, in priority
order: stream fragments (:data:`STREAM_PRIORITY`, live) go ahead of queued ``/say``
jobs (:data:`SAY_PRIORITY`).
"""
from __future__ import annotations

import asyncio
import itertools
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import TypeVar

__all__ = ["SAY_PRIORITY", "STREAM_PRIORITY", "PlanLane"]

T = TypeVar("T")

STREAM_PRIORITY, SAY_PRIORITY = 0, 1
"""Job priorities on the :class:`PlanLane` (lower first): stream fragments are live."""


class PlanLane:
    """One worker thread that runs planning jobs in priority order, then arrival order.

    Args:
        name: the thread's name.
    """

    def __init__(self, name: str = "wavesync-plan"):
        self._jobs: queue.PriorityQueue = queue.PriorityQueue()
        self._order = itertools.count()
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    def submit(self, priority: int, fn: Callable[[], T]) -> Future[T]:
        """Queue ``fn`` (lower ``priority`` first); its future resolves on the lane's thread."""
        future: Future[T] = Future()
        self._jobs.put((priority, next(self._order), fn, future))
        return future

    async def run(self, priority: int, fn: Callable[[], T]) -> T:
        """Await ``fn`` run on the lane."""
        return await asyncio.wrap_future(self.submit(priority, fn))

    def close(self) -> None:
        """Finish the queued jobs, then stop the thread."""
        self._jobs.put((max(STREAM_PRIORITY, SAY_PRIORITY) + 1, next(self._order), None, None))
        self._thread.join()

    def _work(self) -> None:
        while True:
            _, _, fn, future = self._jobs.get()
            if fn is None:
                return
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn())
            except BaseException as exc:        # handed to the awaiting request
                future.set_exception(exc)
