"""Composition: scheduled gestures + minimum-jerk blends -> one joint trajectory.

Each scheduled gesture plays its (styled, time-scaled) motion from its
crossover-in to its crossover-out (``Plan`` windows, ``docs/scheduler.md``).
Every boundary -- rest -> first gesture, gesture -> gesture (gap or hand-over at
a crossover), last gesture -> rest -- is bridged by a quintic (minimum-jerk
shaped) polynomial that matches position, velocity and acceleration at both
ends, so the result is C2.  The trajectory is sampled at the control rate.

Feasibility is enforced, never assumed: every blend is checked against the
position, velocity and acceleration limits on a fine grid (at
:data:`~.params.BLEND_LIMIT_FRACTION` of the limits); a blend that violates them is
lengthened by *delaying* the next gesture, every later gesture and every later
word (a pause, exactly like the scheduler's Eq. 10 delay); if no length up to
:data:`~.params.MAX_BLEND_S` works, :class:`~.blends.InfeasibleBlend` is raised.
The sampled result is checked once more (:func:`~.limit_checks.check_limits`) and
:class:`~.composer.InfeasibleTrajectory` is raised rather than returned when it fails.

Gestures are consumed through the small :class:`~.motions.GestureMotion` protocol
(:class:`~.motions.DMPMotion` for DMP rollouts, :class:`~.motions.KeyframeMotion` for
the ``no_dmp`` ablation's raw keyframes), so the composer knows nothing of libraries
or files.
Design notes and measurements: ``docs/composition.md``.

Modules, one concept each, in the order the composer uses them:

* :mod:`.params` -- what the composer is given: :class:`~.params.JointLimits` (limits,
  rest pose, torque model) and :class:`~.params.ComposeParams`, with their defaults.
* :mod:`.motions` -- the :class:`~.motions.GestureMotion` protocol and its two motions.
* :mod:`.blends` -- one transition (:class:`~.blends.Blend`) and its kinematic length
  search: quintics on the limit grid, Ruckig's jerk-limited moves.
* :mod:`.torque` -- blends within the effort limits: the torque check, the slowing, and
  the searches the composer calls (shortest quintic or move, exact move, bridge).
* :mod:`.cache` -- what is kept: the memo of one dialogue, the cache across dialogues.
* :mod:`.context` -- what every composer step reads (:class:`~.context.Context`) and
  updates (the played windows, the delays).
* :mod:`.windows` -- the played windows: which gestures play, how far their edges may
  be trimmed, their limit check.
* :mod:`.ends` -- the blends from rest into the first gesture and from the last back.
* :mod:`.handovers` -- gesture -> gesture: direct, smoothest, through the rest pose;
  each computed on its own and memoized.
* :mod:`.pieces` -- the composed motion as ordered pieces (:class:`~.pieces.Timeline`).
* :mod:`.composer` -- :func:`~.composer.compose`: the steps in order, the lead-in, the
  shifted plan, the sampled and re-checked :class:`~.composer.Composition`.

Nothing is imported here: import the module that defines a name (or use
``import wavesync_motion as ws``).
"""
