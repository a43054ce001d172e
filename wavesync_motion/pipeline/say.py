"""The main job: text (or a script) in, a synchronized gesture trajectory out.

:func:`say` runs the whole pipeline on embedded defaults — the G1, its shipped
gesture library, the offline scripter (or an OpenAI-compatible LLM when asked),
eSpeak NG speech, the Semantic Importance Wave, the Wavefront schedule, the
composition, the audit and the offline HTML preview — and writes every output into
one folder. ``wavesync say`` is a thin wrapper around it.

Every file is first written into a staging folder inside the output folder and
moved into place only when all of them succeeded, so a failure leaves no new,
half-written output behind.
"""
from __future__ import annotations

import dataclasses
import logging
import os
import re
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .. import limits
from .. import speech as speech_mod
from .._errors import InputError
from .._io import check_output_folder, clean_stale, stage_hook, staged_outputs, write_json_atomic
from .._parallel import fork_map
from ..outputs.plots import plot_siw
from ..outputs.preview.page import export_html
from ..planning.siw import SIW
from ..robot_model.model import Robot
from ..scripting.grounding import grounding_notes
from ..scripting.llm import script_from_llm
from ..scripting.script import Script
from ..scripting.scripter import script_from_text
from .plan import DEFAULT_RATE_HZ, plan_dialogue
from .segment_gestures import load_library

logger = logging.getLogger(__name__)

#: The files :func:`say` writes (``preview.html`` unless ``preview=False``).
OUTPUT_FILES = ("script.json", "speech.wav", "timings.json", "siw.png", "pulses.png", "schedule.json",
                "trajectory.npz", "trajectory.csv", "audit.json", "preview.html")

#: The stages, in order (``progress`` is called with each name before it runs).
STAGES = ("load", "script", "speech", "schedule", "siw", "write", "preview")

#: Words of the text used for the default output folder name ``out/<slug>``.
SLUG_WORDS = 6


def slug(text: str) -> str:
    """A folder name from the first words of ``text`` (``"hello-everyone-welcome"``)."""
    words = re.findall(r"[a-z0-9]+", text.lower())[:SLUG_WORDS]
    return "-".join(words) or "dialogue"


@dataclasses.dataclass(frozen=True, eq=False)
class SayResult:
    """What :func:`say` produced.

    Attributes:
        script: the script that was spoken (:class:`~.script.Script`).
        speech: the synthesized speech before pauses (:class:`~.synthesis.Speech`).
        dialogue: the schedule, trajectory, paused timings and audio, audit
            (:class:`~.result.DialogueResult`).
        out_dir: where the files are, or None when nothing was written.
        files: the written files.
        stage_s: wall time of each stage [s].
        grounding: one line per gesture whose stroke moved onto its lexical affiliate,
            or whose gesture no word of its segment names (:func:`~.grounding.grounding_notes`).
    """

    script: Any
    speech: Any
    dialogue: Any
    out_dir: Path | None
    files: tuple[Path, ...]
    stage_s: Mapping[str, float]
    grounding: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """The audit verdict."""
        return bool(self.dialogue.audit.ok)


def say(text: str | None = None, *, script=None, robot="g1", library=None, out_dir: str | os.PathLike | None = None,
        mode: str = "fluent", alignment: str = "stroke", seed: int = 0, voice: str = "en", rate_wpm: int | None = None,
        llm=None, llm_fallback: bool = False, preview: bool = True, rate_hz: float | None = None,
        progress: Callable[[str], None] | None = None) -> SayResult:
    """Speak ``text`` (or a ``script``) with synchronized gestures.

    Args:
        text: what the robot says; scripted by the offline scripter (default) or by
            ``llm``. Exactly one of ``text`` and ``script`` is given.
        script: a :class:`~.script.Script` or a script JSON path (scene-file format).
        robot: a :class:`~.model.Robot`, a robot name or a profile path.
        library: a :class:`~.store.GestureLibrary`, a folder, or None for the
            robot's shipped library.
        out_dir: output folder (created); None writes nothing.
        mode: ``fluent`` (default), ``full`` (the paper), ``no_siw``, ``no_dmp`` or ``no_wavefront``.
        alignment: ``stroke`` (default) or ``overlap`` (the paper's Eq. 6).
        seed: style seed; the same inputs and seed give the same outputs.
        voice, rate_wpm: eSpeak NG voice and speaking rate [words/min].
        llm: an :class:`~.llm_config.LLMConfig` to script ``text`` with an LLM.
        llm_fallback: use the offline scripter when the LLM fails.
        preview: also write ``preview.html`` (offline Meshcat animation with audio).
        rate_hz: control rate of the trajectory [Hz] (default 100).
        progress: called with each stage name (:data:`STAGES`) as it starts.

    Raises:
        InputError: bad text/script, unknown robot, unwritable output folder, ...
        InfeasibleGesture: a gesture cannot be made feasible (nothing is written).
    """
    if (text is None) == (script is None):
        raise InputError("say", "text", "give exactly one of a text and a script")
    if text is not None and (not isinstance(text, str) or not text.strip()):
        raise InputError("text", "", "nothing to say: the text is empty")
    if text is not None:
        limits.check_text(text, "text")
    times: dict[str, float] = {}
    current: list = []  # [stage name, start time] of the running stage

    def stage(name: str | None) -> None:
        now = time.perf_counter()
        if current:
            times[current[0]] = now - current[1]
        current[:] = [name, now]
        if name is not None and progress is not None:
            progress(name)

    if script is not None and not isinstance(script, Script):
        script = Script.from_json(script)      # a bad or oversized script file fails before anything loads
    stage("load")
    if not isinstance(robot, Robot):
        robot = Robot.load(robot)
    if library is None or isinstance(library, (str, os.PathLike)):
        library = load_library(robot, library)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:           # fail fast, before the slow stages; nothing is created yet
        clean_stale(out)
        check_output_folder(out)
    stage("script")
    stage_hook("script")
    notes: tuple[str, ...] = ()   # a given script (parsed above) is spoken as written: nothing to report
    if script is None:
        if text is None:  # not reached: exactly one of text and script is given (checked above)
            raise InputError("say", "text", "give exactly one of a text and a script")
        types = library.types()
        if llm is not None:
            script = script_from_llm(text, llm, library.vocabulary(), fallback=llm_fallback, types=types)
        else:
            script = script_from_text(text, library.vocabulary(), types)
        notes = tuple(grounding_notes(script, types))
    stage("speech")
    stage_hook("speech")
    kwargs = {} if rate_wpm is None else {"rate_wpm": rate_wpm}
    spoken = speech_mod.synthesize(script, voice=voice, **kwargs)
    stage("schedule")
    stage_hook("schedule")
    dialogue = plan_dialogue(script, spoken.timings, robot, library, mode=mode, alignment=alignment,
                             seed=seed, rate_hz=DEFAULT_RATE_HZ if rate_hz is None else rate_hz,
                             audio=spoken.audio, sample_rate=spoken.sample_rate)
    names: list[str] = []
    if out is not None:
        # the staging folder (beside ``out``) exists only from here on
        with staged_outputs(out) as staging:
            stage("siw")
            stage_hook("siw")
            wave = SIW.from_script(script, dialogue.timings)
            emphasized = [i for span in script.emphasis_spans if span is not None for i in range(span[0], span[1] + 1)]
            stage("write")
            write_json_atomic(staging / "script.json", script.to_json())
            stage_hook("write")
            dialogue.write_files(staging, plot=False)
            # the figures and the page only read what is written: drawn side by side
            drawings: list[Callable[[], object]] = [
                lambda: plot_siw(staging / "siw.png", wave, [w.text for w in dialogue.timings.words], emphasized,
                                 title=f"Semantic Importance Wave (sigma = {wave.sigma_s:g} s), final timeline"),
                lambda: dialogue.plot_pulses(staging / "pulses.png")]
            if preview:
                stage("preview")
                stage_hook("preview")
                drawings.insert(0, lambda: export_html(staging, robot, staging / "preview.html",   # the longest first
                                                       audio=staging / "speech.wav"))
            fork_map(lambda i: drawings[i](), len(drawings), min_items_per_worker=1, warm_first=False)
            names = sorted(f.name for f in staging.iterdir() if f.is_file())
    stage(None)
    files = tuple(out / n for n in names) if out is not None else ()
    return SayResult(script, spoken, dialogue, out, files, dict(times), notes)

