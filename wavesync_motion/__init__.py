"""wavesync-motion: co-speech gestures for humanoid robots (the WaveSync paper).

The public API is re-exported here and imported lazily (``import wavesync_motion``
does not load Pinocchio, PlaCo or matplotlib until a name that needs them is used).
"""
from __future__ import annotations

import importlib
import logging
from typing import TYPE_CHECKING, Any

from ._errors import InfeasibleGesture as InfeasibleGesture
from ._errors import InputError as InputError
from ._errors import ProfileError as ProfileError
from ._errors import WavesyncError as WavesyncError

# The names of ``_LAZY`` below, imported for type checkers only (at run time they
# resolve lazily in ``__getattr__``); tests/test_api.py checks that both lists agree.
if TYPE_CHECKING:
    from .compose import Composition as Composition
    from .compose import InfeasibleBlend as InfeasibleBlend
    from .compose import InfeasibleTrajectory as InfeasibleTrajectory
    from .compose import JointLimits as JointLimits
    from .dialogue import SayResult as SayResult
    from .dialogue import say as say
    from .dmp import DMP as DMP
    from .dmp import Modulation as Modulation
    from .dmp import Rollout as Rollout
    from .feasibility import LimitReport as LimitReport
    from .feasibility import ToppraError as ToppraError
    from .feasibility import ToppraFailure as ToppraFailure
    from .feasibility import check_limits as check_limits
    from .feasibility import position_report as position_report
    from .feasibility import self_collision_distances as self_collision_distances
    from .feasibility import topp_min_duration as topp_min_duration
    from .gesture import PreparedGesture as PreparedGesture
    from .gesture import prepare as prepare
    from .library import Clip as Clip
    from .library import DemoRejected as DemoRejected
    from .library import GestureLibrary as GestureLibrary
    from .library import UnknownGesture as UnknownGesture
    from .llm import LLMConfig as LLMConfig
    from .llm import LLMError as LLMError
    from .metrics import consensus as consensus
    from .metrics import event_weighted as event_weighted
    from .metrics import hbs as hbs
    from .metrics import jerk as jerk
    from .metrics import pam as pam
    from .metrics import scenario_average as scenario_average
    from .metrics import scenario_scores as scenario_scores
    from .pipeline import Audit as Audit
    from .pipeline import DialogueResult as DialogueResult
    from .pipeline import plan_dialogue as plan_dialogue
    from .preview import export_html as export_html
    from .preview import serve as serve
    from .retargeting import Retargeter as Retargeter
    from .retargeting import RetargetOptions as RetargetOptions
    from .retargeting import RetargetReport as RetargetReport
    from .retargeting import RobotMotion as RobotMotion
    from .retargeting import load_robot_motion as load_robot_motion
    from .robot import Robot as Robot
    from .robot import RobotProfile as RobotProfile
    from .script import Script as Script
    from .script import Segment as Segment
    from .scripter import script_from_text as script_from_text
    from .siw import DEFAULT_SIGMA_S as DEFAULT_SIGMA_S
    from .siw import SIW as SIW
    from .smpl import HumanMotion as HumanMotion
    from .smpl import Skeleton as Skeleton
    from .smpl import default_skeleton as default_skeleton
    from .smpl import forward_kinematics as forward_kinematics
    from .smpl import load_amass as load_amass
    from .speech import Speech as Speech
    from .speech import Timings as Timings
    from .speech import align as align
    from .speech import insert_pauses as insert_pauses
    from .speech import load_timings as load_timings
    from .speech import synthesize as synthesize
    from .streaming import Chunk as Chunk
    from .streaming import StreamingPlanner as StreamingPlanner
    from .style import Style as Style
    from .style import cap_style_to_limits as cap_style_to_limits
    from .style import style_for_emotion as style_for_emotion
    from .trajectory import Trajectory as Trajectory
    from .trajectory import load_trajectory as load_trajectory
    from .wavefront import GestureRequest as GestureRequest
    from .wavefront import Plan as Plan
    from .wavefront import ScheduledGesture as ScheduledGesture
    from .wavefront import SchedulerParams as SchedulerParams
    from .wavefront import schedule as schedule
    from .words import Word as Word
    from .words import WordTiming as WordTiming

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
    "Chunk": "streaming", "StreamingPlanner": "streaming",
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
