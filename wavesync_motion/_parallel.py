"""A parallel map over forked workers for the pure, CPU-bound steps of long dialogues.

Preparing a gesture (capping its style against the body, retiming it with TOPP-RA)
takes ~50 ms and depends on nothing but its inputs; a long dialogue prepares
hundreds. :func:`fork_map` runs such a step in forked workers, which inherit the
robot, the library and the step itself (nothing is sent to them), and sends back
only the results. Objects the parent already holds (``shared``: the clips' DMPs)
travel by reference, so a result comes back holding the parent's own objects.

Log records a worker emits are sent back and replayed, in item order, through the
parent's loggers: the output reads the same as a serial run's. A worker that raises
sends nothing back; the parent runs that item itself, so the caller sees the
original exception. Results are those of a serial run, bit for bit (the same code
on the same inherited state).

Workers: ``WAVESYNC_WORKERS`` (1 disables the pool), by default the CPUs this
process may use, at most :data:`MAX_WORKERS`. Without ``fork`` (Windows, or inside
a daemonic process) the map runs serially.
"""
from __future__ import annotations

import io
import logging
import multiprocessing
import os
import pickle
from collections.abc import Callable, Sequence
from typing import Any

from ._errors import InputError

logger = logging.getLogger(__name__)

WORKERS_ENV = "WAVESYNC_WORKERS"
MAX_WORKERS = 8
"""Cap on the default number of workers (the steps are short; more workers mostly add fork time)."""

MIN_ITEMS_PER_WORKER = 8
"""Below this many items per worker the pool costs more than it saves (~30 ms to fork)."""

# what the forked workers inherit: (function, shared objects by id)
_TASK: tuple[Callable[[int], Any], dict[int, int]] | None = None


def workers() -> int:
    """How many workers :func:`fork_map` may use (``WAVESYNC_WORKERS``, else the usable CPUs)."""
    raw = os.environ.get(WORKERS_ENV)
    if raw is not None and raw.strip():
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if n < 1:
            raise InputError(WORKERS_ENV, "", f"expected a whole number of workers >= 1, got {raw[:40]!r}")
        return n
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:         # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, MAX_WORKERS))


class _Collector(logging.Handler):
    """A worker's log handler: keeps the records to send back to the parent."""

    def __init__(self) -> None:
        super().__init__(logging.NOTSET)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        record.msg, record.args = record.getMessage(), None      # arguments may not pickle
        record.exc_info, record.exc_text, record.stack_info = None, None, None
        self.records.append(record)


_COLLECTOR: _Collector | None = None


def _init_worker() -> None:
    """In a new worker: its log records go to the collector only (the parent prints them)."""
    global _COLLECTOR
    _COLLECTOR = _Collector()
    for obj in list(logging.Logger.manager.loggerDict.values()):
        if isinstance(obj, logging.Logger):
            obj.handlers = []
    logging.root.handlers = [_COLLECTOR]


class _Pickler(pickle.Pickler):
    def __init__(self, file: io.BytesIO, shared: dict[int, int]) -> None:
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self._shared = shared

    def persistent_id(self, obj: Any) -> int | None:
        return self._shared.get(id(obj))


class _Unpickler(pickle.Unpickler):
    def __init__(self, file: io.BytesIO, shared: Sequence[object]) -> None:
        super().__init__(file)
        self._shared = shared

    def persistent_load(self, pid: Any) -> object:
        return self._shared[int(pid)]


def _run(i: int) -> tuple[bytes | None, list[logging.LogRecord]]:
    """One item in a worker: (the pickled result or None if it raised, its log records)."""
    assert _TASK is not None and _COLLECTOR is not None
    fn, shared = _TASK
    _COLLECTOR.records = []
    try:
        result = fn(i)
        buf = io.BytesIO()
        _Pickler(buf, shared).dump(result)
        payload: bytes | None = buf.getvalue()
    except Exception:      # the parent runs the item again and raises there
        payload = None
    return payload, _COLLECTOR.records


def fork_map(fn: Callable[[int], Any], n_items: int, *, shared: Sequence[object] = (),
             n_workers: int | None = None, min_items_per_worker: int = MIN_ITEMS_PER_WORKER,
             warm_first: bool = True) -> list[Any]:
    """``[fn(i) for i in range(n_items)]``, in forked workers when that pays (module doc).

    Args:
        fn: a pure function of the item index (it and what it reads are inherited by
            the workers; nothing is pickled on the way there).
        n_items: number of items.
        shared: objects the results may hold that the parent has too; they come back
            as the parent's own objects.
        n_workers: workers to use (default :func:`workers`).
        min_items_per_worker: fewer items per worker run serially (default
            :data:`MIN_ITEMS_PER_WORKER`; 1 for a few long, independent tasks).
        warm_first: run item 0 here before forking (what it builds lazily, the workers
            inherit); False for a few long tasks that should all run side by side.
    """
    n = workers() if n_workers is None else max(1, int(n_workers))
    n = min(n, n_items // max(1, int(min_items_per_worker)))
    if n < 2 or "fork" not in multiprocessing.get_all_start_methods() or multiprocessing.current_process().daemon:
        return [fn(i) for i in range(n_items)]
    global _TASK
    # the first item here: whatever it builds lazily (collision models, imports) the
    # workers then inherit instead of building it each
    out = [fn(0)] if warm_first else []
    first = len(out)
    _TASK = (fn, {id(obj): k for k, obj in enumerate(shared)})
    try:
        with multiprocessing.get_context("fork").Pool(n, initializer=_init_worker) as pool:
            replies = pool.map(_run, range(first, n_items), chunksize=max(1, (n_items - first) // (32 * n)))
    except OSError as exc:       # no resources for a process: serially
        logger.debug("fork_map: no worker pool (%s); running serially", exc)
        return out + [fn(i) for i in range(first, n_items)]
    finally:
        _TASK = None
    for i, (payload, records) in enumerate(replies, start=first):
        if payload is None:       # it raised in the worker: again here, logging and raising as it does
            out.append(fn(i))
            continue
        for record in records:
            logging.getLogger(record.name).handle(record)
        out.append(_Unpickler(io.BytesIO(payload), shared).load())
    return out
