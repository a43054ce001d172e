"""Building a library from a folder of demonstrations over a process pool (:func:`build_library`).

Sidecars are validated and duplicate labels rejected before any IK; each worker
process builds its own :class:`~.retargeting.Retargeter` once and its clips with
:func:`~.clip_build.build_clip`; a rejected demonstration comes back as a
:class:`Rejection` with a one-line reason. Clips are assembled in sorted label order,
so the result depends neither on the completion order nor on the number of jobs; the
library records what the build read (:func:`~.staleness.build_inputs`).
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import logging
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .._errors import WavesyncError
from ..mocap.retargeting import Retargeter, RetargetOptions
from ..robot_model.model import Robot
from .clip import Clip
from .clip_build import build_clip, build_settings
from .errors import DemoRejected
from .sidecar import Sidecar
from .sources import display_path
from .staleness import build_inputs, demo_files
from .store import GestureLibrary

__all__ = ["BuildResult", "Rejection", "build_library"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Rejection:
    """A demonstration the build rejected: its file, the reason kind and the message."""

    source: str
    kind: str
    message: str


_WORKER: dict[str, Any] = {}


def _init_worker(robot_spec: str, options) -> None:
    logging.getLogger("wavesync_motion").setLevel(logging.ERROR)
    robot = Robot.load(robot_spec)
    _WORKER["robot"] = robot
    _WORKER["retargeter"] = Retargeter(robot, options)


def _build_job(demo: str, sidecar: Sidecar) -> tuple[str, dict[str, Any] | None, Rejection | None, dict]:
    try:
        clip, timings = build_clip(demo, _WORKER["robot"], _WORKER["retargeter"], sidecar=sidecar)
    except DemoRejected as exc:
        return demo, None, Rejection(display_path(demo), exc.kind, str(exc)), {}
    except WavesyncError as exc:
        return demo, None, Rejection(display_path(demo), "load", f"{display_path(demo)}: {exc}"), {}
    except Exception as exc:  # noqa: BLE001 - one broken demonstration must not stop the build
        logger.debug("unexpected failure on %s", demo, exc_info=True)
        return demo, None, Rejection(display_path(demo), "load",
                                     f"{display_path(demo)}: {type(exc).__name__}: {exc}"), {}
    return demo, clip.to_dict(), None, timings


@dataclasses.dataclass
class BuildResult:
    """What :func:`build_library` produced.

    Attributes:
        library: the built clips.
        rejections: rejected demonstrations, sorted by file.
        timings: per label: ``ik_frames_per_s``, ``build_s`` (not written to the library).
        elapsed_s: wall time of the build [s].
    """

    library: GestureLibrary
    rejections: list[Rejection]
    timings: dict[str, dict[str, float]]
    elapsed_s: float


def build_library(robot: str | os.PathLike, demos: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
                  *, jobs: int | None = None, options=None,
                  progress: Callable[[str], None] | None = None) -> BuildResult:
    """Build a library from demonstrations over a process pool.

    Sidecars are validated and duplicate labels rejected (the first file in sorted
    order keeps the label) before any IK; each worker builds its own Retargeter once;
    clips are assembled in sorted label order, so the result does not depend on the
    completion order or the number of jobs.

    Args:
        robot: robot name or profile path.
        demos: a folder of ``*.npz`` + ``*.toml`` (default ``retarget/demos``), or files.
        jobs: worker processes (default ``os.cpu_count()``; 1 builds in-process).
        options: :class:`~.retargeting.RetargetOptions`.
        progress: called with each finished demonstration's file name.
    """
    t0 = time.perf_counter()
    options = options or RetargetOptions()
    robot_obj = Robot.load(robot)
    files = demo_files(demos)
    rejections: list[Rejection] = []
    todo: list[tuple[str, Sidecar]] = []
    owner: dict[str, str] = {}
    for f in files:
        try:
            sc = Sidecar.from_file(f.with_suffix(".toml"))
        except DemoRejected as exc:
            rejections.append(Rejection(display_path(f), exc.kind, str(exc)))
            if progress:
                progress(f.name)
            continue
        if sc.label in owner:
            rejections.append(Rejection(display_path(f), "duplicate", f"{display_path(f.with_suffix('.toml'))}: "
                                                                      f"label: duplicate label "
                                                             f"{sc.label!r} (already used by {owner[sc.label]})"))
            if progress:
                progress(f.name)
            continue
        owner[sc.label] = f.name
        todo.append((str(f), sc))
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo) or 1))
    results: dict[str, tuple[dict | None, Rejection | None, dict]] = {}
    if jobs == 1:
        _WORKER.update(robot=robot_obj, retargeter=Retargeter(robot_obj, options))
        for demo, sc in todo:
            _, data, rej, tim = _build_job(demo, sc)
            results[demo] = (data, rej, tim)
            if progress:
                progress(Path(demo).name)
    else:
        ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
        with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker,
                                                    initargs=(str(robot_obj.profile.path), options)) as pool:
            futures = [pool.submit(_build_job, demo, sc) for demo, sc in todo]
            for fut in concurrent.futures.as_completed(futures):
                demo, data, rej, tim = fut.result()
                results[demo] = (data, rej, tim)
                if progress:
                    progress(Path(demo).name)
    settings = build_settings(robot_obj, options)
    library = GestureLibrary(robot_obj, settings=settings, inputs=build_inputs(robot_obj, files, settings))
    timings = {}
    built = []
    for demo in sorted(results):
        data, rej, tim = results[demo]
        if rej is not None:
            rejections.append(rej)
        elif data is not None:  # a job returns either its clip data or a rejection
            built.append((data["label"], data, tim, demo))
    for label, data, tim, demo in sorted(built):
        library.add(Clip(data, robot_obj, source=demo))
        timings[label] = tim
    rejections.sort(key=lambda r: r.source)
    return BuildResult(library, rejections, timings, time.perf_counter() - t0)
