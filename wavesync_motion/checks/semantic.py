"""Measure the semantic grounding of scripts (``docs/semantic.md``).

``python -m wavesync_motion.checks.semantic [--labeled FILE] [--robot g1]`` prints, for the
labeled sentences (default ``tests/data/semantic_sentences.json`` of the checkout),
the sentences of ``scenarios/texts.json`` and, separately, the paper's five scenes:

* **affiliate rate**: of the non-beat gestures, the share whose stroke word (the
  segment's ``emphasized_word``) retrieves that very gesture from the library
  (:meth:`~wavesync_motion.gestures.store.GestureLibrary.find` by label, synonym or tag);
* **function-word ends**: segments other than a text's last that end on a word of
  :data:`~wavesync_motion.scripting.segmentation.NO_END_WORDS`, and (stricter) on any closed-class
  word of :data:`~wavesync_motion.scripting.word_classes.FUNCTION_WORDS`;
* for the labeled set: sentences segmented exactly as labeled, and expected segments
  whose stroke word and gesture are one of the labeled pairs;
* for the paper's scenes: emphasized words of the reference scene files found in
  an emphasis span of the offline script (of 14).
"""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..scripting.script import Script, normalize_word
from ..scripting.scripter import script_from_text
from ..scripting.segmentation import NO_END_WORDS
from ..scripting.word_classes import FUNCTION_WORDS

__all__ = ["GroundingStats", "LabeledStats", "grounding_stats", "labeled_stats", "library_lexicon", "main",
           "paper_emphases"]


def library_lexicon(library: Any) -> tuple[dict[str, list[str]], dict[str, str]]:
    """``(vocabulary, types)`` of a gesture library, as :func:`script_from_text` takes them."""
    return library.vocabulary(), library.types()


@dataclass
class GroundingStats:
    """Counts over scripts (see the module docstring)."""

    gestures: int = 0             #: non-beat gestures
    on_affiliate: int = 0         #: ... whose stroke word retrieves the gesture
    beats: int = 0
    segments: int = 0             #: segments other than a text's last
    no_end_violations: int = 0    #: ... ending on a NO_END_WORDS word
    function_ends: int = 0        #: ... ending on any FUNCTION_WORDS word
    misses: list[str] = field(default_factory=list)

    @property
    def affiliate_rate(self) -> float:
        """Share of non-beat gestures on a word that retrieves them, in [0, 1] (1 when none)."""
        return self.on_affiliate / self.gestures if self.gestures else 1.0


def grounding_stats(scripts: Iterable[Script], library: Any) -> GroundingStats:
    """Affiliate rate and function-word ends of ``scripts`` against ``library``."""
    types = library.types()
    st = GroundingStats()
    for script in scripts:
        segs = script.segments
        for j, seg in enumerate(segs):
            if j < len(segs) - 1:
                st.segments += 1
                last = normalize_word(seg.words[-1])
                st.no_end_violations += last in NO_END_WORDS
                st.function_ends += last in FUNCTION_WORDS
            if seg.action is None:
                continue
            if types.get(seg.action) == "beat" or seg.action == library.default_label:
                st.beats += 1
                continue
            st.gestures += 1
            word = seg.emphasized_word
            clip, how = library.find(word) if word else (None, "fallback")
            if how != "fallback" and clip is not None and clip.label == seg.action:
                st.on_affiliate += 1
            else:
                st.misses.append(f"{seg.text!r}: {seg.action} on {word!r}")
    return st


@dataclass
class LabeledStats:
    """Agreement with a labeled set."""

    sentences: int = 0
    segmented_exactly: int = 0
    expected_segments: int = 0
    matched_segments: int = 0     #: expected segments the scripter also produced (same text)
    gesture_correct: int = 0      #: ... whose stroke word and gesture are a labeled pair
    errors: list[str] = field(default_factory=list)

    @property
    def segmentation_accuracy(self) -> float:
        """Share of sentences segmented exactly as labeled, in [0, 1]."""
        return self.segmented_exactly / self.sentences if self.sentences else 1.0

    @property
    def gesture_accuracy(self) -> float:
        """Correct stroke word -> gesture over all expected segments (unmatched ones count wrong)."""
        return self.gesture_correct / self.expected_segments if self.expected_segments else 1.0


def _norm_text(text: str) -> str:
    return " ".join(text.split())


def _pair_ok(seg: Any, expected: Sequence[Mapping[str, str]]) -> bool:
    if not expected:
        return seg.action is None
    word = seg.emphasized_word
    if seg.action is None or word is None:
        return False
    key = [normalize_word(w) for w in word.split()]
    return any([normalize_word(w) for w in e["stroke"].split()] == key and e["gesture"] == seg.action
               for e in expected)


def labeled_stats(doc: Mapping[str, Any], vocabulary: Mapping[str, Iterable[str]], types: Mapping[str, str]
                  ) -> tuple[LabeledStats, list[Script]]:
    """Score the offline scripter on a labeled set (``tests/data/semantic_sentences.json`` format)."""
    st = LabeledStats()
    scripts = []
    for item in doc["sentences"]:
        script = script_from_text(item["text"], vocabulary, types)
        scripts.append(script)
        st.sentences += 1
        got = {_norm_text(s.text): s for s in script.segments}
        want = [_norm_text(s["text"]) for s in item["segments"]]
        exact = [_norm_text(s.text) for s in script.segments] == want
        st.segmented_exactly += exact
        if not exact:
            st.errors.append(f"segments {[s.text for s in script.segments]} != {[s['text'] for s in item['segments']]}")
        for exp in item["segments"]:
            st.expected_segments += 1
            seg = got.get(_norm_text(exp["text"]))
            if seg is None:
                continue
            st.matched_segments += 1
            if _pair_ok(seg, exp["expected"]):
                st.gesture_correct += 1
            else:
                st.errors.append(f"{seg.text!r}: got {seg.action} on {seg.emphasized_word!r}, "
                                 f"want {[(e['stroke'], e['gesture']) for e in exp['expected']] or None}")
    return st, scripts


def paper_emphases(scene_files: Iterable[Path], vocabulary: Mapping[str, Iterable[str]] | None = None,
                   types: Mapping[str, str] | None = None) -> tuple[int, int, list[Script]]:
    """``(found, total, scripts)``: the reference scenes' emphasized words that the
    offline script of the same text puts in an emphasis span."""
    found = total = 0
    scripts = []
    for f in scene_files:
        ref = Script.from_json(f)
        script = script_from_text(ref.text, vocabulary, types)
        scripts.append(script)
        keys = [normalize_word(w) for w in script.words]
        mine = {i for span in script.emphasis_spans if span is not None for i in range(span[0], span[1] + 1)}
        for ref_span in ref.emphasis_spans:
            if ref_span is None:
                continue
            total += 1
            want = [normalize_word(w) for w in ref.words[ref_span[0]:ref_span[1] + 1]]
            # the same text: word indices agree; check the words too
            span = set(range(ref_span[0], ref_span[1] + 1))
            found += span <= mine and [keys[i] for i in sorted(span)] == want
    return found, total, scripts


def _report(name: str, st: GroundingStats, out: list[str]) -> None:
    out.append(f"{name}: affiliate rate {st.on_affiliate}/{st.gestures} = {100 * st.affiliate_rate:.1f} % "
               f"(and {st.beats} beats); non-final segments ending on a NO_END word {st.no_end_violations}/"
               f"{st.segments}, on any function word {st.function_ends}/{st.segments}")
    out += [f"    miss: {m}" for m in st.misses]


def main(argv: Sequence[str] | None = None) -> int:
    """Print the grounding report (the module docstring); returns 0."""
    from .. import _paths
    from ..pipeline.segment_gestures import load_library
    from ..robot_model.model import Robot

    p = argparse.ArgumentParser(prog="python -m wavesync_motion.checks.semantic", description=__doc__.splitlines()[0])
    p.add_argument("--labeled", type=Path, default=None, help="labeled sentences (JSON)")
    p.add_argument("--robot", default="g1", help="robot whose shipped library retrieves the gestures")
    p.add_argument("-v", "--verbose", action="store_true", help="list every disagreement")
    args = p.parse_args(argv)
    library = load_library(Robot.load(args.robot), None)
    vocabulary, types = library_lexicon(library)
    out: list[str] = []
    root = _paths.project_root()
    labeled = args.labeled or (root / "tests" / "data" / "semantic_sentences.json" if root else None)
    if labeled is not None and Path(labeled).is_file():
        doc = json.loads(Path(labeled).read_text(encoding="utf-8"))
        ls, scripts = labeled_stats(doc, vocabulary, types)
        out.append(f"labeled set ({ls.sentences} sentences): segmented as labeled {ls.segmented_exactly}/"
                   f"{ls.sentences} = {100 * ls.segmentation_accuracy:.1f} %; stroke word -> gesture as labeled "
                   f"{ls.gesture_correct}/{ls.expected_segments} = {100 * ls.gesture_accuracy:.1f} % "
                   f"({ls.gesture_correct}/{ls.matched_segments} of the segments found)")
        if args.verbose:
            out += [f"    {e}" for e in ls.errors]
        _report("labeled set", grounding_stats(scripts, library), out)
    scen = _paths.data_dir("scenarios")
    texts = json.loads((scen / "texts.json").read_text(encoding="utf-8"))
    tscripts = [script_from_text(t, vocabulary, types) for t in texts.get("sentences", []) + texts.get("dialogues", [])]
    _report("scenarios/texts.json", grounding_stats(tscripts, library), out)
    found, total, pscripts = paper_emphases(sorted(scen.glob("s*.json")), vocabulary, types)
    out.append(f"paper's scenes S1-S5: emphases {found}/{total}")
    _report("paper's scenes S1-S5", grounding_stats(pscripts, library), out)
    print("\n".join(out))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
