"""wavesync-motion: co-speech gestures for humanoid robots (the WaveSync paper).

The public API is re-exported here and imported lazily (``import wavesync_motion``
does not load Pinocchio, PlaCo or matplotlib until a name that needs them is used).
"""
from __future__ import annotations

import importlib
import logging
from typing import TYPE_CHECKING, Any

from ._errors import InfeasibleGesture, InputError, ProfileError, WavesyncError

# The names of ``_LAZY`` below, imported for type checkers only (at run time they
# resolve lazily in ``__getattr__``); tests/test_api.py checks that both lists agree.
if TYPE_CHECKING:
    from .robot import Robot as Robot, RobotProfile as RobotProfile
    from .smpl import (
        HumanMotion as HumanMotion, Skeleton as Skeleton, default_skeleton as default_skeleton,
        forward_kinematics as forward_kinematics, load_amass as load_amass,
    )
    from .retargeting import (
        RetargetOptions as RetargetOptions, RetargetReport as RetargetReport, Retargeter as Retargeter,
        RobotMotion as RobotMotion, load_robot_motion as load_robot_motion,
    )
    from .dmp import DMP as DMP, Modulation as Modulation, Rollout as Rollout
    from .style import (
        Style as Style, cap_style_to_limits as cap_style_to_limits, style_for_emotion as style_for_emotion,
    )
    from .script import Script as Script, Segment as Segment
    from .scripter import script_from_text as script_from_text
    from .llm import LLMConfig as LLMConfig, LLMError as LLMError
    from .speech import (
        Speech as Speech, Timings as Timings, align as align, insert_pauses as insert_pauses,
        load_timings as load_timings, synthesize as synthesize,
    )
    from .words import Word as Word, WordTiming as WordTiming
    from .siw import DEFAULT_SIGMA_S as DEFAULT_SIGMA_S, SIW as SIW
    from .wavefront import (
        GestureRequest as GestureRequest, Plan as Plan, ScheduledGesture as ScheduledGesture,
        SchedulerParams as SchedulerParams, schedule as schedule,
    )
    from .feasibility import (
        LimitReport as LimitReport, ToppraError as ToppraError, ToppraFailure as ToppraFailure,
        check_limits as check_limits, position_report as position_report,
        self_collision_distances as self_collision_distances, topp_min_duration as topp_min_duration,
    )
    from .library import (
        Clip as Clip, DemoRejected as DemoRejected, GestureLibrary as GestureLibrary,
        UnknownGesture as UnknownGesture,
    )
    from .gesture import PreparedGesture as PreparedGesture, prepare as prepare
    from .compose import (
        Composition as Composition, InfeasibleBlend as InfeasibleBlend,
        InfeasibleTrajectory as InfeasibleTrajectory, JointLimits as JointLimits,
    )
    from .trajectory import Trajectory as Trajectory, load_trajectory as load_trajectory
    from .pipeline import Audit as Audit, DialogueResult as DialogueResult, plan_dialogue as plan_dialogue
    from .dialogue import SayResult as SayResult, say as say
    from .metrics import (
        consensus as consensus, event_weighted as event_weighted, hbs as hbs, jerk as jerk, pam as pam,
        scenario_average as scenario_average, scenario_scores as scenario_scores,
    )
    from .preview import export_html as export_html, serve as serve

logging.getLogger(__name__).addHandler(logging.NullHandler())

__version__ = "0.1.0"

#: public name → submodule that defines it
_LAZY = {
    # robots and demonstrations
    "Robot": "robot", "RobotProfile": "robot",
    "HumanMotion": "smpl", "Skeleton": "smpl", "default_skeleton": "smpl", "forward_kinematics": "smpl",
    "load_amass": "smpl",
    "RetargetOptions": "retargeting", "RetargetReport": "retargeting", "Retargeter": "retargeting",
    "RobotMotion": "retargeting", "load_robot_motion": "retargeting",
    # motion primitives and style
    "DMP": "dmp", "Modulation": "dmp", "Rollout": "dmp",
    "Style": "style", "cap_style_to_limits": "style", "style_for_emotion": "style",
    # speech and semantics
    "Script": "script", "Segment": "script", "script_from_text": "scripter",
    "LLMConfig": "llm", "LLMError": "llm",
    "Speech": "speech", "Timings": "speech", "Word": "words", "WordTiming": "words", "align": "speech",
    "insert_pauses": "speech", "load_timings": "speech", "synthesize": "speech",
    "DEFAULT_SIGMA_S": "siw", "SIW": "siw",
    # scheduling and feasibility
    "GestureRequest": "wavefront", "Plan": "wavefront", "ScheduledGesture": "wavefront",
    "SchedulerParams": "wavefront", "schedule": "wavefront",
    "LimitReport": "feasibility", "ToppraError": "feasibility", "ToppraFailure": "feasibility",
    "check_limits": "feasibility", "position_report": "feasibility",
    "self_collision_distances": "feasibility", "topp_min_duration": "feasibility",
    # gesture library
    "Clip": "library", "DemoRejected": "library", "GestureLibrary": "library", "UnknownGesture": "library",
    "PreparedGesture": "gesture", "prepare": "gesture",
    # composition and the whole pipeline
    "Composition": "compose", "InfeasibleBlend": "compose", "InfeasibleTrajectory": "compose",
    "JointLimits": "compose", "Trajectory": "trajectory", "load_trajectory": "trajectory",
    "Audit": "pipeline", "DialogueResult": "pipeline", "plan_dialogue": "pipeline",
    "SayResult": "dialogue", "say": "dialogue",
    # evaluation and preview
    "consensus": "metrics", "event_weighted": "metrics", "hbs": "metrics", "jerk": "metrics", "pam": "metrics",
    "scenario_average": "metrics", "scenario_scores": "metrics",
    "export_html": "preview", "serve": "preview",
}

__all__ = sorted([
    "InfeasibleGesture", "InputError", "ProfileError", "WavesyncError", "__version__", *_LAZY,
])


if not TYPE_CHECKING:  # hidden from type checkers, so that a misspelt ``ws.X`` is reported
    def __getattr__(name: str) -> Any:
        """Import the submodule that defines ``name`` (a key of ``_LAZY``) on first use."""
        module = _LAZY.get(name)
        if module is None:
            raise AttributeError(f"module 'wavesync_motion' has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{module}", __name__), name)
        globals()[name] = value
        return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
