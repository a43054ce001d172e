"""What :func:`~.plan.plan_dialogue` produced, and the output folder it writes.

:class:`DialogueResult` holds the plan, the composition, the trajectory, the timings
and audio with every pause inserted, and the audit; it writes ``schedule.json``,
``trajectory.npz``/``.csv``, ``timings.json``, ``speech.wav`` (with audio),
``audit.json`` and ``pulses.png``, all or nothing.
"""
from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._io import staged_outputs, write_json_atomic, write_npz_atomic, write_text_atomic
from ..planning.composition.composer import Composition
from ..planning.trajectory import Trajectory
from ..planning.wavefront import Plan
from ..speech import write_wav
from .dialogue_audit import Audit
from .segment_gestures import SegmentGesture

__all__ = ["DialogueResult", "trajectory_csv"]


@dataclass(frozen=True, eq=False)
class DialogueResult:
    """Everything :func:`~.plan.plan_dialogue` produced.

    Attributes:
        robot_name: the robot's name.
        plan: the final plan (scheduler + composer delays), final timeline.
        composition: the composer's result (blends, windows, lead-in).
        trajectory: the sampled trajectory (t from 0, same clock as the audio).
        timings: word timings with every pause inserted.
        audio: the audio with the pauses (int16, (n_samples,)), or None.
        sample_rate: of ``audio`` [Hz], or None.
        audit: the audit.
        gestures: the prepared gestures, one per plan gesture.
        emphasized_words: per plan gesture, the emphasized word or phrase (or None).
        seed: the seed used.
    """

    robot_name: str
    plan: Plan
    composition: Composition
    trajectory: Trajectory
    timings: Any
    audio: np.ndarray | None
    sample_rate: int | None
    audit: Audit
    gestures: tuple[SegmentGesture, ...]
    emphasized_words: tuple[str | None, ...]
    seed: int
    _siw: Any = field(default=None, repr=False)
    robot_profile: str = ""
    profile_hash: str = ""

    def schedule_json(self) -> dict[str, Any]:
        """The ``schedule.json`` object (:meth:`Plan.to_json` plus the pipeline's fields)."""
        doc = self.plan.to_json(robot=self.robot_name, emphasized_words=list(self.emphasized_words))
        doc.update({"seed": self.seed, "rate_hz": self.trajectory.rate_hz,
                    "lead_in_s": self.composition.lead_in_s})
        if self.profile_hash:      # what a reader of the folder may load (Robot.from_record)
            doc.update({"robot_profile": self.robot_profile, "profile_hash": self.profile_hash})
        for g, pg, w in zip(doc["gestures"], self.gestures, self.composition.windows):
            g["topp_min_duration_s"] = pg.topp_min_duration_s
            g["uniform_min_duration_s"] = pg.uniform_min_duration_s
            if pg.prepared.retimed_min_duration_s is not None:
                g["retimed_min_duration_s"] = pg.prepared.retimed_min_duration_s
            g["emotion"] = pg.emotion
            g["requested_action"] = pg.requested
            g["played_s"] = None if w is None else [w[0], w[1]]
        doc["blends"] = [{"kind": b.kind, "before": b.before, "after": b.after, "t0_s": b.t0_s,
                          "duration_s": b.duration_s, "delay_s": b.delay_s} for b in self.composition.blends]
        return doc

    def timings_json(self) -> dict[str, Any]:
        """The ``timings.json`` object: the shifted words and the pauses."""
        doc = self.timings.to_json()
        doc["pauses"] = [{"word_index": int(p.word_index), "delay_s": float(p.delay_s)} for p in self.plan.pauses]
        doc["total_delay_s"] = self.plan.total_delay_s
        if self.audio is not None and self.sample_rate:
            doc["audio_duration_s"] = round(len(self.audio) / self.sample_rate, 6)
        return doc

    def write(self, out_dir: str | os.PathLike, *, plot: bool = True) -> list[Path]:
        """Write every output file into ``out_dir``; returns their paths.

        All or nothing (:func:`~._io.staged_outputs`): the files are written into a
        staging folder beside ``out_dir``, which then replaces ``out_dir`` as a whole
        (an existing output folder's old files never mix with the new ones). A
        failure leaves ``out_dir`` as it was.

        Raises:
            InputError: ``out_dir`` is a non-empty folder that is not a wavesync output folder.
            OutputError: the disk is full, read-only, ...
        """
        out = Path(out_dir)
        with staged_outputs(out) as tmp:
            names = self.write_files(tmp, plot=plot)
        return [out / n for n in names]

    def write_files(self, folder: Path, *, plot: bool = True) -> list[str]:
        """Write the output files into an existing (staging) ``folder``; their names, sorted."""
        tr = self.trajectory
        write_json_atomic(folder / "schedule.json", self.schedule_json())
        derivatives = {k: np.asarray(v) for k, v in (("qd", tr.qd), ("qdd", tr.qdd)) if v is not None}
        write_npz_atomic(folder / "trajectory.npz", t=np.asarray(tr.t), q=np.asarray(tr.q),
                         joint_names=np.array(tr.joint_names), rate=np.float64(tr.rate_hz), **derivatives)
        write_text_atomic(folder / "trajectory.csv", trajectory_csv(tr))
        write_json_atomic(folder / "timings.json", self.timings_json())
        if self.audio is not None and self.sample_rate:
            write_wav(folder / "speech.wav", self.audio, self.sample_rate)
        write_json_atomic(folder / "audit.json", self.audit.to_json())
        if plot:
            self.plot_pulses(folder / "pulses.png")
        return sorted(f.name for f in folder.iterdir() if f.is_file())

    def plot_pulses(self, path: Path) -> None:
        """Write ``pulses.png`` (the schedule, see :func:`~.plots.plot_pulses`) to ``path``."""
        from ..outputs.plots import plot_pulses  # looked up per call (tests patch it)

        plot_pulses(self.plan, path, title=f"{self.robot_name}: {self.plan.params.mode}, {self.plan.params.alignment}; "
                                           f"total delay {1e3 * self.plan.total_delay_s:.0f} ms, "
                                           f"audit {'ok' if self.audit.ok else 'NOT ok'}")


def trajectory_csv(tr: Trajectory) -> str:
    """CSV text: header ``t,<joint names>``, one row per sample, 9 significant digits."""
    buf = io.StringIO()
    buf.write(",".join(("t",) + tuple(tr.joint_names)) + "\n")
    np.savetxt(buf, np.column_stack([tr.t, tr.q]), delimiter=",", fmt="%.9g")
    return buf.getvalue()
