"""Online jerk-limited re-targeting of a joint goal with ruckig, one `update` per control cycle.

`JointRetargeter` streams a time-synchronised, jerk-limited trajectory from the current joint
state towards a goal that may change on any cycle (e.g. a handover pose that follows the
person's hand). Every change is planned from the current position, velocity and acceleration,
so position, velocity and acceleration stay continuous and within limits across goal jumps,
speed-limit changes and stops. `plan_retarget_trajectory` computes the same trajectory offline,
so a caller can collision-check the whole path before streaming it.

Only ruckig's community features are used: intermediate waypoints are a Pro feature that calls
a cloud service, so every trajectory here goes straight from a state to one target.

One module over 500 lines: one online re-targeter (ruckig) with the input checks and the
continuous-joint unwrapping it needs on every update.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import ruckig  # no stubs: pyproject's ignore_missing_imports covers it (import-not-found)

from motion.exceptions import PlanningError
from motion.trajectory import GEN3_CONTINUOUS, JointTrajectory

_TWO_PI = 2.0 * math.pi

DEFAULT_JERK_RATIO: float = 10.0
"""Default ``jerk_max / a_max`` [1/s]: the acceleration ramps to its limit in 0.1 s."""


def _check_scale(value: object, name: str) -> float:
    """``value`` as a float in (0, 1]; ValueError naming ``name`` otherwise."""
    try:
        scale = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        scale = math.nan
    if not 0.0 < scale <= 1.0:  # also rejects NaN
        raise ValueError(f"{name} must be in (0, 1], got {value!r}")
    return scale


def _check_dt(dt: object) -> float:
    try:
        period = float(dt)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        period = math.nan
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f"dt must be a positive finite period [s], got {dt!r}")
    return period


@dataclass(frozen=True)
class RetargetOptions:
    """Options of `JointRetargeter` and `plan_retarget_trajectory`.

    Attributes
    ----------
    velocity_scale
        Factor (0, 1] applied to ``v_max``.
    acceleration_scale
        Factor (0, 1] applied to ``a_max`` while moving to a goal.
    jerk_max
        Jerk limit [rad/s^3]: a scalar for every joint or one value per joint (stored as a
        float or a tuple, so options stay hashable and comparable). None uses
        ``DEFAULT_JERK_RATIO * a_max`` (unscaled a_max, so the jerk does not drop with
        ``acceleration_scale`` or during a stop).
    stop_acceleration_scale
        Factor (0, 1] applied to ``a_max`` while braking after `JointRetargeter.stop`; None
        uses ``acceleration_scale``. Raise it to stop in a shorter distance than the arm
        normally accelerates.
    """

    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    jerk_max: float | Sequence[float] | np.ndarray | None = None
    stop_acceleration_scale: float | None = None

    def __post_init__(self) -> None:
        _check_scale(self.velocity_scale, "RetargetOptions.velocity_scale")
        _check_scale(self.acceleration_scale, "RetargetOptions.acceleration_scale")
        if self.stop_acceleration_scale is not None:
            _check_scale(self.stop_acceleration_scale, "RetargetOptions.stop_acceleration_scale")
        if self.jerk_max is not None:
            jerk = np.asarray(self.jerk_max, dtype=float)
            if jerk.ndim > 1 or not np.all(np.isfinite(jerk)) or np.any(jerk <= 0.0):
                raise ValueError(
                    "RetargetOptions.jerk_max must be a positive finite scalar or 1-D sequence "
                    f"[rad/s^3], got {self.jerk_max!r}"
                )
            value = float(jerk) if jerk.ndim == 0 else tuple(float(x) for x in jerk)
            object.__setattr__(self, "jerk_max", value)


@dataclass(frozen=True)
class RetargetState:
    """Commanded joint state, returned by `JointRetargeter.update` (and set by ``reset``).

    Attributes
    ----------
    position
        Joint positions, shape (n,) [rad]. Continuous joints are unwrapped (continuous in
        time), so they may leave (-pi, pi].
    velocity
        Joint velocities, shape (n,) [rad/s].
    acceleration
        Joint accelerations, shape (n,) [rad/s^2].
    finished
        True when at the goal and at rest, or stopped (after `JointRetargeter.stop`) and at
        rest. Also true when holding still with no goal set.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    finished: bool


# ------------------------------------------------------------------ validation helpers
def _vector_list(x: object, n: int, name: str) -> tuple[np.ndarray, list[float]]:
    """``x`` as a finite float array of shape (n,) (a copy) and as a list.

    ValueError naming ``name`` otherwise. Checked on the list: ``np.isfinite(...).all()``
    costs ~1 us on 7 values, five times as much, and `set_target` may run every cycle.
    """
    arr = np.array(x, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    values: list[float] = arr.tolist()
    if not all(map(math.isfinite, values)):
        raise ValueError(f"{name} must be finite, got {values}")
    return arr, values


def _vector(x: object, n: int, name: str) -> np.ndarray:
    """``x`` as a finite float array of shape (n,); ValueError naming ``name`` otherwise."""
    return _vector_list(x, n, name)[0]


def _limits(
    v_max: np.ndarray, a_max: np.ndarray, options: RetargetOptions
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Joint count n, scaled velocity limits, unscaled acceleration limits and jerk limits.

    The acceleration is scaled by the caller: moving and stopping use different factors.
    """
    v = np.array(v_max, dtype=float)
    if v.ndim != 1 or v.shape[0] == 0:
        raise ValueError(f"v_max must have shape (n,), got {v.shape}")
    n = v.shape[0]
    v = _vector(v, n, "v_max")
    a = _vector(a_max, n, "a_max")
    if np.any(v <= 0.0):
        raise ValueError(f"v_max must be positive [rad/s], got {v.tolist()}")
    if np.any(a <= 0.0):
        raise ValueError(f"a_max must be positive [rad/s^2], got {a.tolist()}")
    if options.jerk_max is None:
        j = DEFAULT_JERK_RATIO * a
    else:
        j = np.asarray(options.jerk_max, dtype=float)
        if j.ndim == 0:
            j = np.full(n, float(j))
        elif j.shape != (n,):
            raise ValueError(f"RetargetOptions.jerk_max must have {n} values, got {j.shape[0]}")
    return n, v * options.velocity_scale, a, j


def _continuous_joints(continuous: object, n: int) -> tuple[int, ...]:
    """Indices of the continuous joints from a boolean mask (n,); None: Gen3's when n = 7."""
    if continuous is None:
        return tuple(np.flatnonzero(GEN3_CONTINUOUS).tolist()) if n == 7 else ()
    mask = np.asarray(continuous)
    if mask.shape != (n,) or mask.dtype != bool:
        raise ValueError(f"continuous must be a boolean mask of shape ({n},), got "
                         f"{mask.dtype} {mask.shape}")
    return tuple(np.flatnonzero(mask).tolist())


def _unwrap_goal(goal: list[float], q: Sequence[float], joints: tuple[int, ...]) -> list[float]:
    """Shift ``goal``'s continuous ``joints`` in place by whole turns to the nearest equivalent
    of ``q``, and return it.

    Only exact multiples of 2 pi are subtracted, so a goal that needs no shift is kept
    bit-for-bit (the offline plan and the stream then see the same target). Plain floats:
    cheaper than numpy on 7 values, and this runs every cycle when the goal moves.
    """
    for i in joints:
        turns = round((goal[i] - q[i]) / _TWO_PI)
        if turns:
            goal[i] -= _TWO_PI * turns
    return goal


def _planning_error(exc: Exception, what: str) -> PlanningError:
    # ruckig's message starts with a newline and ends with a dump of the whole input.
    text = " ".join(str(exc).split())
    return PlanningError(f"ruckig failed to {what}: {text}")


_WORKING = ruckig.Result.Working
_FINISHED = ruckig.Result.Finished


def _result_error(result: object, what: str) -> PlanningError:
    name = getattr(result, "name", str(result))
    return PlanningError(f"ruckig failed to {what}: Result.{name}")


# ------------------------------------------------------------------ streaming
class JointRetargeter:
    """Online jerk-limited trajectory generation towards a goal that may change every cycle.

    Call `reset` with the current joint state, `set_target` whenever the goal changes, and
    `update` once per control cycle; `update` returns the commanded state ``dt`` later.
    Ruckig replans only on cycles where its input changed (new goal, new speed limit, stop,
    reset), from the current position, velocity and acceleration, so the command stays
    continuous and within the limits.

    Parameters
    ----------
    v_max
        Velocity limits, shape (n,) [rad/s].
    a_max
        Acceleration limits, shape (n,) [rad/s^2].
    dt
        Control period [s].
    options
        Defaults to `RetargetOptions()`.
    continuous
        Mask (n,) of continuous joints, whose goals are shifted by whole turns to the nearest
        equivalent of the current position so the arm never takes the long way round.
        Defaults to `GEN3_CONTINUOUS` when n = 7, else no joint.

    Raises
    ------
    ValueError
        On inconsistent shapes, non-finite or non-positive limits, or ``dt <= 0``.

    Notes
    -----
    The goal is reached with zero velocity and acceleration, all joints arriving together
    (ruckig's time synchronisation). No position limits are enforced: goals are expected to
    be checked (e.g. with `plan_retarget_trajectory`) before they are streamed. An instance
    is not thread-safe.
    """

    def __init__(
        self,
        v_max: np.ndarray,
        a_max: np.ndarray,
        dt: float,
        options: RetargetOptions | None = None,
        continuous: np.ndarray | None = None,
    ) -> None:
        self._options = options or RetargetOptions()
        n, v, a, j = _limits(v_max, a_max, self._options)
        self._n = n
        self._dt = _check_dt(dt)
        self._continuous = _continuous_joints(continuous, n)
        self._v = v
        stop_scale = self._options.stop_acceleration_scale or self._options.acceleration_scale
        # Limits are kept as lists: ruckig properties take lists ~4x faster than arrays.
        self._a_move = (a * self._options.acceleration_scale).tolist()
        self._a_stop = (a * stop_scale).tolist()
        self._zeros = [0.0] * n

        # One input / output pair for the whole life of the instance: no per-cycle allocation.
        self._otg = ruckig.Ruckig(n, self._dt)
        self._inp = ruckig.InputParameter(n)
        self._out = ruckig.OutputParameter(n)
        self._inp.max_velocity = v.tolist()
        self._inp.max_acceleration = self._a_move
        self._inp.max_jerk = j.tolist()
        self._inp.target_velocity = self._zeros
        self._inp.target_acceleration = self._zeros

        self._speed = 1.0
        self._goal: list[float] | None = None  # as given
        self._goal_unwrapped: list[float] | None = None
        self._stopping = False
        self._state: RetargetState | None = None

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of joints."""
        return self._n

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self._dt

    @property
    def state(self) -> RetargetState:
        """Latest commanded state (that of `reset` until the first `update`)."""
        if self._state is None:
            raise RuntimeError("JointRetargeter.state read before reset(): no current state")
        return self._state

    @property
    def goal(self) -> np.ndarray | None:
        """Goal being pursued, shape (n,) [rad], continuous joints unwrapped to the nearest
        equivalent of the state at `set_target` / `reset`; None before any goal and after
        `stop`."""
        g = self._goal_unwrapped if self._goal_unwrapped is not None else self._goal
        return None if g is None else np.array(g)

    @property
    def speed_limit(self) -> float:
        """Current factor (0, 1] on the velocity limits (see `set_speed_limit`)."""
        return self._speed

    @property
    def stopping(self) -> bool:
        """True after `stop` until the next `set_target`."""
        return self._stopping

    # ------------------------------------------------------------------ commands
    def reset(
        self, q: np.ndarray, qd: np.ndarray | None = None, qdd: np.ndarray | None = None
    ) -> None:
        """Set the current joint state, e.g. sampled from the trajectory being followed.

        Parameters
        ----------
        q
            Positions, shape (n,) [rad].
        qd
            Velocities, shape (n,) [rad/s]; default zero. May exceed the limits: ruckig then
            brakes back within them first.
        qdd
            Accelerations, shape (n,) [rad/s^2]; default zero.

        Notes
        -----
        A goal set earlier is kept (re-unwrapped against ``q``); without one the retargeter
        holds ``q``. A `stop` in progress stays in force.
        """
        n = self._n
        q, q_list = _vector_list(q, n, "q")
        qd = np.zeros(n) if qd is None else _vector(qd, n, "qd")
        qdd = np.zeros(n) if qdd is None else _vector(qdd, n, "qdd")
        self._inp.current_position = q_list
        self._inp.current_velocity = qd.tolist()
        self._inp.current_acceleration = qdd.tolist()
        self._state = RetargetState(q, qd, qdd, finished=False)
        self._otg.reset()
        if not self._stopping:
            if self._goal is None:
                self._inp.target_position = q_list
            else:
                self._apply_goal(q_list)

    def set_target(self, q_goal: np.ndarray) -> None:
        """Pursue ``q_goal`` [rad], shape (n,), from the next `update`; ends a `stop`.

        Continuous joints are shifted by whole turns to the nearest equivalent of the current
        position (`goal` returns the shifted goal).
        """
        self._goal = _vector_list(q_goal, self._n, "q_goal")[1]
        if self._stopping:
            self._stopping = False
            self._inp.control_interface = ruckig.ControlInterface.Position
            self._inp.max_acceleration = self._a_move
        if self._state is None:
            self._goal_unwrapped = None  # unwrapped by reset(), once the position is known
        else:
            # ruckig's copy of the position: the returned state's arrays are the caller's.
            self._apply_goal(self._inp.current_position)

    def set_speed_limit(self, scale: float) -> None:
        """Scale the velocity limits by ``scale`` in (0, 1] from the next `update`.

        Applies on top of `RetargetOptions.velocity_scale` (e.g. to cap the tool speed near a
        person). When the current velocity exceeds the new limit, ruckig first brakes within
        the acceleration and jerk limits, so the limit holds only after a short transient
        (about ``(|v| - v_limit) / a_max + a_max / j_max``).
        """
        self._speed = _check_scale(scale, "speed limit scale")
        self._inp.max_velocity = (self._v * self._speed).tolist()

    def stop(self) -> None:
        """Brake smoothly to rest and hold there, from the next `update`.

        Switches ruckig to velocity control with target velocity and acceleration 0 (jerk
        limited, acceleration limited by `RetargetOptions.stop_acceleration_scale`). Cancels
        the goal; `set_target` resumes position control.
        """
        self._stopping = True
        self._goal = None
        self._goal_unwrapped = None
        self._inp.control_interface = ruckig.ControlInterface.Velocity
        self._inp.max_acceleration = self._a_stop

    def update(self) -> RetargetState:
        """Advance one control period ``dt`` and return the new commanded state.

        Raises
        ------
        RuntimeError
            If `reset` was never called.
        PlanningError
            When ruckig reports an error (its message is included). The state does not
            advance; the same input fails again until `set_target` or `stop` changes it.
        """
        if self._state is None:
            raise RuntimeError("JointRetargeter.update() called before reset(): set the "
                               "current joint state first")
        out = self._out
        try:
            result = self._otg.update(self._inp, out)
        except ruckig.RuckigError as exc:
            raise _planning_error(exc, "update the trajectory") from exc
        # Enum members are singletons: identity tests are the cheapest check.
        if result is not _WORKING and result is not _FINISHED:
            raise _result_error(result, "update the trajectory")
        out.pass_to_input(self._inp)
        self._state = RetargetState(
            np.array(out.new_position),
            np.array(out.new_velocity),
            np.array(out.new_acceleration),
            result is _FINISHED,
        )
        return self._state

    # ------------------------------------------------------------------ internals
    def _apply_goal(self, q: Sequence[float]) -> None:
        assert self._goal is not None
        self._goal_unwrapped = _unwrap_goal(list(self._goal), q, self._continuous)
        self._inp.target_position = self._goal_unwrapped


# ------------------------------------------------------------------ offline
def plan_retarget_trajectory(
    q0: np.ndarray,
    qd0: np.ndarray | None,
    qdd0: np.ndarray | None,
    q_goal: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    options: RetargetOptions | None = None,
    dt: float = 1.0 / 240.0,
    continuous: np.ndarray | Sequence[bool] | None = None,
) -> JointTrajectory:
    """Whole jerk-limited trajectory from a state to ``q_goal``, sampled every ``dt``.

    The trajectory `JointRetargeter` streams after ``reset(q0, qd0, qdd0)`` and
    ``set_target(q_goal)``: sample k is the state after k updates (to ~1e-12), so a caller can
    collision-check the path before streaming it.

    Parameters
    ----------
    q0, qd0, qdd0
        Current positions [rad], velocities [rad/s] and accelerations [rad/s^2], shape (n,);
        None velocities / accelerations mean zero.
    q_goal
        Goal positions, shape (n,) [rad]; continuous joints are unwrapped to the nearest
        equivalent of ``q0``.
    v_max, a_max
        Velocity [rad/s] and acceleration [rad/s^2] limits, shape (n,).
    options
        Defaults to `RetargetOptions()` (``stop_acceleration_scale`` is unused).
    dt
        Sampling period [s].
    continuous
        Mask (n,) of continuous joints; defaults to `GEN3_CONTINUOUS` when n = 7.

    Returns
    -------
    JointTrajectory
        Samples at ``0, dt, 2 dt, ...`` plus the final instant (ending at ``q_goal`` at rest);
        one sample when the state is already at rest at the goal.

    Raises
    ------
    ValueError
        On inconsistent shapes, non-finite values, non-positive limits or ``dt``.
    PlanningError
        When ruckig reports an error (its message is included).
    """
    opts = options or RetargetOptions()
    n, v, a, j = _limits(v_max, a_max, opts)
    dt = _check_dt(dt)
    q, q_list = _vector_list(q0, n, "q0")
    qd = np.zeros(n) if qd0 is None else _vector(qd0, n, "qd0")
    qdd = np.zeros(n) if qdd0 is None else _vector(qdd0, n, "qdd0")
    joints = _continuous_joints(continuous, n)
    goal = _unwrap_goal(_vector_list(q_goal, n, "q_goal")[1], q_list, joints)

    inp = ruckig.InputParameter(n)
    inp.current_position = q_list
    inp.current_velocity = qd.tolist()
    inp.current_acceleration = qdd.tolist()
    inp.target_position = goal
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = v.tolist()
    inp.max_acceleration = (a * opts.acceleration_scale).tolist()
    inp.max_jerk = j.tolist()
    traj = ruckig.Trajectory(n)
    try:
        result = ruckig.Ruckig(n).calculate(inp, traj)
    except ruckig.RuckigError as exc:
        raise _planning_error(exc, "plan the trajectory") from exc
    if result is not _WORKING and result is not _FINISHED:
        raise _result_error(result, "plan the trajectory")

    duration = float(traj.duration)
    # k * dt, not a running sum, so the sample times match the streamed cycles.
    times = np.arange(int(math.floor(duration / dt)) + 1) * dt
    if duration - times[-1] > 1e-9:
        times = np.append(times, duration)
    pos = np.empty((times.shape[0], n))
    vel = np.empty_like(pos)
    acc = np.empty_like(pos)
    for k, t in enumerate(times.tolist()):
        pos[k], vel[k], acc[k] = traj.at_time(t)
    return JointTrajectory(times, pos, vel, acc)
