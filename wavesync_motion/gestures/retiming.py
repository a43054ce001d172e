"""Non-uniform retiming of a DMP gesture: a time-varying phase rate shaped by TOPP-RA.

A DMP's rollout is a closed-form function of its normalized phase ``s`` in [0, 1]
(``q(s)``, with ``q_s`` and ``q_ss`` analytic; the path). Uniform time scaling plays
it at a constant phase rate ``ds/dt = 1 / D``; a gesture whose path has one fast
stretch is then slowed everywhere by that stretch. A *retiming* plays the same path
with a phase that follows a time map ``s = sigma(t)``::

    dq/dt   = q_s sigma'
    d2q/dt2 = q_ss sigma'^2 + q_s sigma''
    d3q/dt3 = q_sss sigma'^3 + 3 q_ss sigma' sigma'' + q_s sigma'''

The time map is described by its *time density* ``h(s) = dt/ds * (1 / D)``, a positive
C2 cubic spline with ``integral_0^1 h ds = 1`` (uniform scaling is ``h = 1``). With
``g = 1 / h`` the phase rate is ``sigma' = g(s) / D``, so velocity, acceleration and
jerk scale exactly as ``1/D``, ``1/D^2`` and ``1/D^3``: for a fixed shape ``h`` the
shortest duration within velocity, acceleration and jerk limits is a closed form
(:func:`shape_min_duration`), and every longer duration is feasible too. The stroke,
at path phase ``phi``, is played at the time fraction ``H(phi) = integral_0^phi h``.

The shape comes from TOPP-RA: its time-optimal path speed ``sd(s)`` under the
velocity and acceleration limits (bang-bang, not jerk-limited, so not playable as
is), capped where the path's own third derivative alone would break the jerk limit
(``sd <= cbrt(j / |q_sss|)``), is clipped to :data:`SHAPE_SPEED_RANGE` around its median, inverted into a
density, smoothed over :data:`SHAPE_SMOOTHING` of the phase and normalized; the
gesture is played with ``h_lambda = (1 - lambda) + lambda * h_topp`` for the
``lambda`` of :data:`SHAPE_LAMBDAS` whose minimum duration (velocity, acceleration
*and jerk*, on :data:`SHAPE_GRID_POINTS` phase points) is within
:data:`SHAPE_TOLERANCE` of the best (the least non-uniform of the near-best: the
demonstration's own timing is kept where it costs little). ``lambda = 0`` is uniform
scaling, so the bound is never worse than uniform scaling's. Design notes:
``docs/gesture.md`` ("Fluent retiming").
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicSpline, PPoly
from scipy.ndimage import gaussian_filter1d

from ..checks.limit_checks import UNIFORM_BOUND_MARGIN
from .dmp import DMP
from .modulation import Modulation

if TYPE_CHECKING:
    from ..robot_model.dynamics import TorqueModel

logger = logging.getLogger(__name__)

__all__ = [
    "SHAPE_GRID_POINTS",
    "SHAPE_LAMBDAS",
    "PhaseShape",
    "RetimedMotion",
    "Retiming",
    "path_derivatives",
    "retime",
    "shape_min_duration",
]

#: Phase points on which the limits of a shape are evaluated (a 2 s gesture: 1.7 ms
#: apart; the margin below covers what lies between them).
SHAPE_GRID_POINTS = 1201
#: Phase samples of the shape grid at which joint torques are bounded (every 4th of
#: :data:`SHAPE_GRID_POINTS`: three RNEA passes each, ~30 µs per sample on the G1).
TORQUE_GRID_POINTS = 301
#: Knots of the time-density spline.
SHAPE_KNOTS = 121
#: Blends between uniform scaling (0) and the TOPP-RA shape (1) that are tried.
SHAPE_LAMBDAS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: A shape within this fraction of the best minimum duration is preferred when it is
#: less non-uniform.
SHAPE_TOLERANCE = 0.05
#: TOPP-RA's path speed is clipped to [1/3, 3] times its median before it becomes a
#: shape: its zeros at the ends and its spikes through near-static stretches (holds)
#: would otherwise make the density unbounded, or rush a hold away.
SHAPE_SPEED_RANGE = 3.0
#: Gaussian smoothing width of the TOPP-RA density, as a fraction of the phase: the
#: bang-bang optimum has corners, and the jerk grows with the density's curvature.
SHAPE_SMOOTHING = 0.02
#: Fraction of the velocity, acceleration and jerk limits withheld from the bound
#: (as for uniform scaling): the grid misses little between its points.
SHAPE_MARGIN = UNIFORM_BOUND_MARGIN
#: (waypoints of the path spline, TOPP-RA grid intervals) tried in turn: TOPP-RA's
#: ``FailUncontrollable`` on these slow, smooth paths is numerical (a near-hold at an
#: end), and another sampling of the same path goes through.
TOPP_SHAPE_ATTEMPTS = ((101, 200), (76, 150), (151, 300), (51, 100))


@dataclass(frozen=True, eq=False)
class PhaseShape:
    """A time density ``h(s) > 0`` on the phase [0, 1], ``integral h = 1`` (C2 cubic spline).

    Attributes:
        knots: phases of the spline knots, shape (k,).
        density: ``h`` at the knots, shape (k,).
        blend: the ``lambda`` it was built with (0 = uniform scaling).
    """

    knots: np.ndarray
    density: np.ndarray
    blend: float = 0.0
    _h: CubicSpline = field(init=False, repr=False)
    _H: PPoly = field(init=False, repr=False)
    _grid: np.ndarray = field(init=False, repr=False)
    _grid_H: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        spline = CubicSpline(self.knots, self.density, bc_type="natural")
        total = float(spline.integrate(0.0, 1.0))
        object.__setattr__(self, "_h", CubicSpline(self.knots, np.asarray(self.density) / total, bc_type="natural"))
        object.__setattr__(self, "_H", self._h.antiderivative())
        grid = np.linspace(0.0, 1.0, 4 * len(self.knots) + 1)
        object.__setattr__(self, "_grid", grid)
        object.__setattr__(self, "_grid_H", self._H(grid))

    @classmethod
    def uniform(cls) -> PhaseShape:
        """``h = 1``: uniform time scaling."""
        return cls(np.array([0.0, 0.5, 1.0]), np.ones(3), 0.0)

    @property
    def is_uniform(self) -> bool:
        """Whether this is uniform time scaling."""
        return self.blend == 0.0

    def density_derivatives(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``h``, ``h_s``, ``h_ss`` at phases ``s`` (shape (K,) each)."""
        s = np.asarray(s, dtype=float)
        return self._h(s), self._h(s, 1), self._h(s, 2)

    def time_fraction(self, s: np.ndarray | float) -> np.ndarray | float:
        """``H(s) = integral_0^s h``: the fraction of the duration at which phase ``s`` is played."""
        out = self._H(np.clip(np.asarray(s, dtype=float), 0.0, 1.0))
        return float(out) if np.ndim(out) == 0 else out

    def phase(self, u: np.ndarray) -> np.ndarray:
        """The phase played at time fraction ``u`` in [0, 1] (the inverse of :meth:`time_fraction`)."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        s = np.interp(u, self._grid_H, self._grid)
        for _ in range(4):               # Newton on H(s) = u; H' = h > 0
            s = np.clip(s - (self._H(s) - u) / self._h(s), 0.0, 1.0)
        return s


def path_derivatives(dmp: DMP, modulation: Modulation, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """``q``, ``q_s``, ``q_ss``, ``q_sss`` of the styled path at phases ``s`` (shape (K, n) each).

    ``q_s`` and ``q_ss`` are the DMP's analytic derivatives; ``q_sss`` is their
    second-order finite difference on ``s`` (which must be a fine, increasing grid).
    """
    q, q_s, q_ss = _path(dmp, modulation, s)
    return q, q_s, q_ss, np.gradient(q_ss, s, axis=0, edge_order=2)


def _path(dmp: DMP, modulation: Modulation, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``q``, ``q_s``, ``q_ss`` of the styled path at phases ``s`` (the DMP's analytic
    derivatives at tau = 1, rescaled from time to phase), shape (K, n) each."""
    T = dmp.duration_s
    r = dmp.rollout(np.asarray(s) * T, tau=1.0, modulation=modulation)
    assert r.qd is not None and r.qdd is not None
    return r.q, r.qd * T, r.qdd * (T * T)


def _unit_profiles(shape: PhaseShape, s: np.ndarray, q_s: np.ndarray, q_ss: np.ndarray,
                   q_sss: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity, acceleration and jerk at duration 1 s along the path, shape (K, n) each."""
    h, hs, hss = shape.density_derivatives(s)
    g = (1.0 / h)[:, None]
    gs = (-hs / (h * h))[:, None]
    gdd = ((3.0 * hs * hs - h * hss) / h ** 5)[:, None]        # g g_s^2 + g^2 g_ss
    vel = q_s * g
    acc = q_ss * g * g + q_s * g * gs
    jerk = q_sss * g ** 3 + 3.0 * q_ss * g * g * gs + q_s * gdd
    return vel, acc, jerk


def shape_min_duration(shape: PhaseShape, s: np.ndarray, q_s: np.ndarray, q_ss: np.ndarray, q_sss: np.ndarray,
                       velocity: np.ndarray, acceleration: np.ndarray, jerk: np.ndarray | None,
                       margin: float = SHAPE_MARGIN, torque: PathTorque | None = None) -> float:
    """Shortest duration [s] at which the path, played with ``shape``, keeps the limits.

    Velocity scales as 1/D, acceleration as 1/D^2 and jerk as 1/D^3, so
    ``D_min = max(max|V|/v, sqrt(max|A|/a), cbrt(max|J|/j))`` over joints and the
    phase grid ``s``, with ``V, A, J`` the profiles at D = 1 s and the limits reduced
    by ``margin``. ``jerk`` None: no jerk limit. ``torque``: the path's torque
    coefficients (:class:`PathTorque`); the torque bound is closed-form too.
    """
    vel, acc, jrk = _unit_profiles(shape, s, q_s, q_ss, q_sss)
    keep = 1.0 - margin
    d = max(float(np.max(np.abs(vel) / (keep * velocity), initial=0.0)),
            math.sqrt(float(np.max(np.abs(acc) / (keep * acceleration), initial=0.0))))
    if jerk is not None:
        d = max(d, float(np.cbrt(np.max(np.abs(jrk) / (keep * jerk), initial=0.0))))
    if torque is not None:
        d = max(d, torque.min_duration(shape))
    return d


@dataclass(frozen=True, eq=False)
class PathTorque:
    """Torque coefficients of a path on the phase grid: ``tau = a s'' + b s'^2 + c``
    (:meth:`~.dynamics.TorqueModel.path_coefficients`), on the joints with an effort limit.

    Played with a shape ``h`` in duration D, ``s' = g / D`` and ``s'' = g g_s / D^2``
    (``g = 1/h``), so ``tau = c + (a g g_s + b g^2) / D^2 = c + T / D^2``. Each sample
    needs ``|c + T x| <= L`` for ``x = 1/D^2``: ``x <= (L - c)/T`` where T > 0,
    ``x <= (L + c)/(-T)`` where T < 0, a closed-form bound like the kinematic ones.

    Attributes:
        s: the phase grid, shape (K,).
        a, b, c: shape (K, m) [N·m] on it.
        limit: the planning limits [N·m], shape (m,): the room above the path's
            gravity torques less the margin (:meth:`~.dynamics.TorqueModel.planning_limit`).
    """

    s: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    limit: np.ndarray

    @classmethod
    def build(cls, torque: TorqueModel, s: np.ndarray, q: np.ndarray, q_s: np.ndarray, q_ss: np.ndarray,
              margin: float = SHAPE_MARGIN, label: str = "gesture") -> PathTorque:
        """The coefficients of the path ``q`` (shape (K, n)) at phases ``s`` (K,) and its
        phase derivatives.

        Raises:
            InfeasibleGesture: gravity alone exceeds an effort limit on the path.
        """
        m = torque.limited
        a, b, c = torque.path_coefficients(q, q_s, q_ss)
        torque.check_gravity(c, label, lambda k, _: f" at phase {k / max(len(q) - 1, 1):.3f}")
        return cls(np.asarray(s, dtype=float), a[:, m], b[:, m], c[:, m], torque.planning_limit(c, margin)[m])

    def min_duration(self, shape: PhaseShape) -> float:
        """Shortest duration [s] at which ``shape`` keeps the torques within :attr:`limit`."""
        if not self.limit.size:
            return 0.0
        h, hs, _ = shape.density_derivatives(self.s)
        g = (1.0 / h)[:, None]
        gs = (-hs / (h * h))[:, None]
        dyn = self.a * (g * gs) + self.b * (g * g)          # torque at D = 1 s, less gravity
        room = np.where(dyn > 0, self.limit - self.c, self.limit + self.c)
        with np.errstate(divide="ignore"):
            need = np.abs(dyn) / np.maximum(room, 1e-12)     # 1 / x_max = D_min^2 per sample
        return math.sqrt(float(np.max(need, initial=0.0)))


_TOPP_CONSTRAINTS: dict[bytes, list] = {}


def _topp_constraints(velocity: np.ndarray, acceleration: np.ndarray) -> list:
    """TOPP-RA's joint velocity and acceleration constraints at :data:`SHAPE_MARGIN` inside
    the limits [rad/s], [rad/s^2] (shape (n,) each), built once per pair of limits: they
    hold only the limits (a path is given to each solve), and building one formats its
    arrays for a debug message, a few ms per gesture."""
    import toppra.constraint as constraint

    v, a = np.asarray(velocity, dtype=float), np.asarray(acceleration, dtype=float)
    key = v.tobytes() + b"|" + a.tobytes()
    hit = _TOPP_CONSTRAINTS.get(key)
    if hit is None:
        keep = 1.0 - SHAPE_MARGIN
        hit = [constraint.JointVelocityConstraint(np.column_stack([-keep * v, keep * v])),
               constraint.JointAccelerationConstraint(np.column_stack([-keep * a, keep * a]))]
        _TOPP_CONSTRAINTS[key] = hit
    return hit


def _topp_speed(q: np.ndarray, s: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                label: str) -> tuple[np.ndarray, np.ndarray, float] | None:
    """TOPP-RA's time-optimal path speed on the phase-parametrized path.

    Returns ``(grid phases, sd at them, TOPP-RA's minimum duration [s])``, or None when
    TOPP-RA fails (logged; the caller falls back to uniform scaling).
    """
    import toppra
    import toppra.algorithm as algo

    constraints = _topp_constraints(velocity, acceleration)
    toppra_log = logging.getLogger("toppra")
    level = toppra_log.level
    toppra_log.setLevel(logging.ERROR)     # its warnings on an attempt that is retried are noise
    try:
        for waypoints, gridpoints in TOPP_SHAPE_ATTEMPTS:
            idx = np.linspace(0, len(s) - 1, waypoints).round().astype(int)
            try:
                path = toppra.SplineInterpolator(s[idx], q[idx])
                inst = algo.TOPPRA(constraints, path, gridpoints=np.linspace(0.0, 1.0, gridpoints + 1),
                                   parametrizer="ParametrizeConstAccel")
                sd = inst.compute_parameterization(0.0, 0.0)[1]
            except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
                logger.debug("%s: TOPP-RA shape attempt failed (%s)", label, exc)
                continue
            if sd is not None and np.all(np.isfinite(sd)):
                break
            logger.debug("%s: TOPP-RA shape attempt failed (%s)", label, inst.problem_data.return_code)
        else:
            logger.info("%s: TOPP-RA found no shape; uniform scaling", label)
            return None
    finally:
        toppra_log.setLevel(level)
    grid = np.asarray(inst.problem_data.gridpoints, dtype=float)
    sd = np.sqrt(np.maximum(np.asarray(sd, dtype=float) ** 2, 0.0))
    # duration of the optimum: ds / mean speed on each interval (sd is piecewise const-accel)
    seg = np.diff(grid) / np.maximum(0.5 * (sd[1:] + sd[:-1]), 1e-12)
    return grid, sd, float(np.sum(seg))


def _topp_shape(grid: np.ndarray, sd: np.ndarray, blend: float) -> PhaseShape:
    """The shape ``(1 - blend) + blend * h_topp`` from TOPP-RA's speed ``sd`` on ``grid``."""
    med = float(np.median(sd[sd > 0])) if np.any(sd > 0) else 1.0
    speed = np.clip(sd, med / SHAPE_SPEED_RANGE, med * SHAPE_SPEED_RANGE)
    knots = np.linspace(0.0, 1.0, SHAPE_KNOTS)
    dens = np.interp(knots, grid, 1.0 / speed)
    dens = gaussian_filter1d(dens, SHAPE_SMOOTHING * (SHAPE_KNOTS - 1), mode="nearest")
    dens = dens / np.mean(dens)
    return PhaseShape(knots, (1.0 - blend) + blend * dens, blend)


@dataclass(frozen=True, eq=False)
class Retiming:
    """The retiming chosen for a styled path, and its bounds.

    Attributes:
        shape: the phase shape played.
        min_duration_s: its shortest duration within the velocity, acceleration and
            jerk limits [s].
        uniform_min_duration_s: the same for uniform scaling (``lambda = 0``) [s].
        topp_min_duration_s: TOPP-RA's time-optimal duration (velocity and
            acceleration only, not playable under a jerk limit) [s], or NaN if it failed.
    """

    shape: PhaseShape
    min_duration_s: float
    uniform_min_duration_s: float
    topp_min_duration_s: float


def retime(dmp: DMP, modulation: Modulation, velocity: np.ndarray, acceleration: np.ndarray,
           jerk: np.ndarray | None, *, label: str = "gesture", torque: TorqueModel | None = None) -> Retiming:
    """Choose the phase shape of a styled DMP path (see the module doc).

    Args:
        dmp: the clip's DMP.
        modulation: its style.
        velocity, acceleration: limits [rad/s], [rad/s^2], shape (n_joints,).
        jerk: limits [rad/s^3], shape (n_joints,), or None.
        label: for logs.
        torque: the robot's :class:`~.dynamics.TorqueModel` when its effort limits
            bound the durations (:class:`PathTorque`), else None.

    Raises:
        InfeasibleGesture: with ``torque``, gravity alone exceeds an effort limit.
    """
    s = np.linspace(0.0, 1.0, SHAPE_GRID_POINTS)
    q, q_s, q_ss, q_sss = path_derivatives(dmp, modulation, s)
    v, a = np.asarray(velocity, dtype=float), np.asarray(acceleration, dtype=float)
    j = None if jerk is None else np.asarray(jerk, dtype=float)
    pt = None
    if torque is not None and len(torque.limited):
        k = np.linspace(0, len(s) - 1, TORQUE_GRID_POINTS).round().astype(int)
        pt = PathTorque.build(torque, s[k], q[k], q_s[k], q_ss[k], label=label)
    uniform = PhaseShape.uniform()
    d_uni = shape_min_duration(uniform, s, q_s, q_ss, q_sss, v, a, j, torque=pt)
    topp = _topp_speed(q, s, v, a, label)
    if topp is None:
        return Retiming(uniform, d_uni, d_uni, math.nan)
    grid, sd, d_topp = topp
    if j is not None:      # TOPP-RA knows no jerk: cap its speed where q_sss alone would exceed the limit
        cap = np.min(np.cbrt((1.0 - SHAPE_MARGIN) * j / np.maximum(np.abs(q_sss), 1e-12)), axis=1)
        sd = np.minimum(sd, np.interp(grid, s, cap))
    candidates = [(uniform, d_uni)]
    for lam in SHAPE_LAMBDAS[1:]:
        shape = _topp_shape(grid, sd, lam)
        candidates.append((shape, shape_min_duration(shape, s, q_s, q_ss, q_sss, v, a, j, torque=pt)))
    best = min(d for _, d in candidates)
    shape, d_min = next((sh, d) for sh, d in candidates if d <= best * (1.0 + SHAPE_TOLERANCE))
    logger.debug("%s: retimed with lambda %.2f: %.3f s (uniform %.3f s, TOPP-RA %.3f s)", label, shape.blend,
                 d_min, d_uni, d_topp)
    return Retiming(shape, d_min, d_uni, d_topp)


@dataclass(frozen=True, eq=False)
class RetimedMotion:
    """A styled DMP played along a :class:`PhaseShape` (a :class:`~.motions.GestureMotion`).

    Attributes:
        dmp: the clip's DMP.
        modulation: its style.
        shape: the phase shape.
        nominal_duration_s: D0 [s].
        stroke_phase: the *time* fraction of the stroke, ``H(path stroke phase)``.
        path_stroke_phase: the stroke's phase on the path (the clip's).
        label: the gesture's label.
    """

    dmp: DMP
    modulation: Modulation
    shape: PhaseShape
    nominal_duration_s: float
    stroke_phase: float
    path_stroke_phase: float
    label: str = "gesture"

    @classmethod
    def build(cls, dmp: DMP, modulation: Modulation, shape: PhaseShape, nominal_duration_s: float,
              path_stroke_phase: float, label: str = "gesture") -> RetimedMotion:
        """The motion, with its stroke's time fraction computed from the shape."""
        return cls(dmp, modulation, shape, float(nominal_duration_s),
                   float(shape.time_fraction(path_stroke_phase)), float(path_stroke_phase), label)

    def phase(self, t_local_s: np.ndarray, duration_s: float) -> np.ndarray:
        """The path phase played at local times [s] (shape (K,)) of a gesture of ``duration_s``."""
        return self.shape.phase(np.asarray(t_local_s, dtype=float) / duration_s)

    def sample(self, t_local_s: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions [rad], velocities [rad/s], accelerations [rad/s^2], each (K, n_joints)."""
        t = np.clip(np.asarray(t_local_s, dtype=float), 0.0, duration_s)
        s = self.phase(t, duration_s)
        q, q_s, q_ss = _path(self.dmp, self.modulation, s)
        h, hs, _ = self.shape.density_derivatives(s)
        rate = (1.0 / (h * duration_s))[:, None]                  # ds/dt
        rate_d = (-hs / (h ** 3 * duration_s ** 2))[:, None]     # d2s/dt2 = g g_s / D^2
        return q, q_s * rate, q_ss * rate * rate + q_s * rate_d
