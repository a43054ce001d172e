"""wavesync-motion: co-speech gestures for humanoid robots (the WaveSync paper).

The public API is re-exported here and imported lazily (``import wavesync_motion``
does not load Pinocchio, PlaCo or matplotlib until a name that needs them is used).
"""
from __future__ import annotations

import importlib
import logging
from typing import Any

from ._errors import InfeasibleGesture, InputError, ProfileError, WavesyncError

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
    "LimitReport": "feasibility", "ToppraError": "feasibility", "check_limits": "feasibility",
    "self_collision_distances": "feasibility", "topp_min_duration": "feasibility",
    # gesture library
    "Clip": "library", "DemoRejected": "library", "GestureLibrary": "library", "UnknownGesture": "library",
    # composition and the whole pipeline
    "Composition": "compose", "InfeasibleBlend": "compose", "InfeasibleTrajectory": "compose",
    "JointLimits": "compose", "Trajectory": "compose",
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


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'wavesync_motion' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
