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
    from .checks.limit_checks import LimitReport as LimitReport
    from .checks.limit_checks import check_limits as check_limits
    from .checks.metrics import consensus as consensus
    from .checks.metrics import event_weighted as event_weighted
    from .checks.metrics import hbs as hbs
    from .checks.metrics import jerk as jerk
    from .checks.metrics import pam as pam
    from .checks.metrics import scenario_average as scenario_average
    from .checks.metrics import scenario_scores as scenario_scores
    from .checks.self_collision import self_collision_distances as self_collision_distances
    from .checks.topp import ToppraFailure as ToppraFailure
    from .checks.topp import topp_min_duration as topp_min_duration
    from .gestures.clip import Clip as Clip
    from .gestures.dmp import DMP as DMP
    from .gestures.dmp import Rollout as Rollout
    from .gestures.errors import DemoRejected as DemoRejected
    from .gestures.errors import UnknownGesture as UnknownGesture
    from .gestures.modulation import Modulation as Modulation
    from .gestures.preparation import PreparedGesture as PreparedGesture
    from .gestures.preparation import prepare as prepare
    from .gestures.store import GestureLibrary as GestureLibrary
    from .gestures.style import Style as Style
    from .gestures.style import cap_style_to_limits as cap_style_to_limits
    from .gestures.style import style_for_emotion as style_for_emotion
    from .live.chunk import Chunk as Chunk
    from .live.streaming import StreamingPlanner as StreamingPlanner
    from .mocap.quality import RetargetReport as RetargetReport
    from .mocap.retargeting import Retargeter as Retargeter
    from .mocap.retargeting import RetargetOptions as RetargetOptions
    from .mocap.robot_motion import RobotMotion as RobotMotion
    from .mocap.robot_motion import load_robot_motion as load_robot_motion
    from .mocap.smpl import HumanMotion as HumanMotion
    from .mocap.smpl import Skeleton as Skeleton
    from .mocap.smpl import default_skeleton as default_skeleton
    from .mocap.smpl import forward_kinematics as forward_kinematics
    from .mocap.smpl import load_amass as load_amass
    from .outputs.preview.page import export_html as export_html
    from .outputs.preview.viewer import serve as serve
    from .pipeline.dialogue_audit import Audit as Audit
    from .pipeline.plan import plan_dialogue as plan_dialogue
    from .pipeline.result import DialogueResult as DialogueResult
    from .pipeline.say import SayResult as SayResult
    from .pipeline.say import say as say
    from .planning.composition.blends import InfeasibleBlend as InfeasibleBlend
    from .planning.composition.composer import Composition as Composition
    from .planning.composition.composer import InfeasibleTrajectory as InfeasibleTrajectory
    from .planning.composition.params import JointLimits as JointLimits
    from .planning.schedule_types import GestureRequest as GestureRequest
    from .planning.schedule_types import Plan as Plan
    from .planning.schedule_types import ScheduledGesture as ScheduledGesture
    from .planning.schedule_types import SchedulerParams as SchedulerParams
    from .planning.siw import DEFAULT_SIGMA_S as DEFAULT_SIGMA_S
    from .planning.siw import SIW as SIW
    from .planning.trajectory import Trajectory as Trajectory
    from .planning.trajectory import load_trajectory as load_trajectory
    from .planning.wavefront import schedule as schedule
    from .robot_model.joint_limits import position_report as position_report
    from .robot_model.model import Robot as Robot
    from .robot_model.profile import RobotProfile as RobotProfile
    from .scripting.llm_config import LLMConfig as LLMConfig
    from .scripting.llm_config import LLMError as LLMError
    from .scripting.script import Script as Script
    from .scripting.script import Segment as Segment
    from .scripting.scripter import script_from_text as script_from_text
    from .speech import Speech as Speech
    from .speech import Timings as Timings
    from .speech import align as align
    from .speech import insert_pauses as insert_pauses
    from .speech import load_timings as load_timings
    from .speech import synthesize as synthesize
    from .speech.words import Word as Word
    from .speech.words import WordTiming as WordTiming

logging.getLogger(__name__).addHandler(logging.NullHandler())

__version__ = "0.1.0"

#: submodule -> the public names it defines, in pipeline order (one line per module)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "robot_model.profile": ("RobotProfile",),
    "robot_model.model": ("Robot",),
    "robot_model.joint_limits": ("position_report",),
    "mocap.smpl": ("HumanMotion", "Skeleton", "default_skeleton", "forward_kinematics", "load_amass",),
    "mocap.retargeting": ("RetargetOptions", "Retargeter",),
    "mocap.quality": ("RetargetReport",),
    "mocap.robot_motion": ("RobotMotion", "load_robot_motion",),
    "gestures.dmp": ("DMP", "Rollout",),
    "gestures.modulation": ("Modulation",),
    "gestures.style": ("Style", "cap_style_to_limits", "style_for_emotion",),
    "gestures.errors": ("DemoRejected", "UnknownGesture",),
    "gestures.clip": ("Clip",),
    "gestures.store": ("GestureLibrary",),
    "gestures.preparation": ("PreparedGesture", "prepare",),
    "speech.words": ("Word", "WordTiming",),
    "speech": ("Speech", "Timings", "align", "insert_pauses", "load_timings", "synthesize",),
    "scripting.script": ("Script", "Segment",),
    "scripting.scripter": ("script_from_text",),
    "scripting.llm_config": ("LLMConfig", "LLMError",),
    "planning.siw": ("DEFAULT_SIGMA_S", "SIW",),
    "planning.schedule_types": ("GestureRequest", "Plan", "ScheduledGesture", "SchedulerParams",),
    "planning.wavefront": ("schedule",),
    "planning.composition.params": ("JointLimits",),
    "planning.composition.blends": ("InfeasibleBlend",),
    "planning.composition.composer": ("Composition", "InfeasibleTrajectory",),
    "planning.trajectory": ("Trajectory", "load_trajectory",),
    "checks.topp": ("ToppraFailure", "topp_min_duration",),
    "checks.limit_checks": ("LimitReport", "check_limits",),
    "checks.self_collision": ("self_collision_distances",),
    "pipeline.dialogue_audit": ("Audit",),
    "pipeline.result": ("DialogueResult",),
    "pipeline.plan": ("plan_dialogue",),
    "pipeline.say": ("SayResult", "say",),
    "live.chunk": ("Chunk",),
    "live.streaming": ("StreamingPlanner",),
    "checks.metrics": ("consensus", "event_weighted", "hbs", "jerk", "pam", "scenario_average", "scenario_scores",),
    "outputs.preview.page": ("export_html",),
    "outputs.preview.viewer": ("serve",),
}
#: public name -> submodule that defines it
_LAZY = {name: module for module, names in _EXPORTS.items() for name in names}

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
