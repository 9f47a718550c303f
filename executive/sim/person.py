"""A scripted receiving person: torso, right arm (shoulder, elbow, wrist, hand) across the table.

The hand is a light rigid body driven by a force-limited constraint, so what it does to the object
is physical: it grasps by a fixed constraint when it reaches the part a person holds, pulls with a
bounded force, and lets go when the grip is overloaded. The arm segments are visual only, laid out
each step by two-link inverse kinematics from the shoulder to the wrist.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from executive.config import PersonConfig
from executive.sim.bullet import pybullet as p
from perception.types import FloatArray, HumanKeypoints

HAND_LENGTH = 0.08  # wrist to palm centre, m
HAND_MASS = 0.5  # kg; a lighter hand lets a taken object sag (docs/calibration.md)
GRASP_RADIUS = 0.015  # the hand closes once the palm is this close to the part, m
PULL_RAMP = 0.5  # s from no pull to the full pull force
OVERLOAD_TIME = 0.1  # s a grip must be overloaded before the hand lets go
RAIL_FORCE = 40.0  # N a pulling hand resists across its pull with
PRESS_TIME = 5.0  # s a pressing hand (pushes, lifts) keeps at it before giving up
PRESS_CONTACT = 0.03  # m: the palm presses only while this close to the part
PASSIVE_DRAG = 0.05  # a relaxed hand lets go once dragged this far from where it closed, m


class PersonState(enum.Enum):
    ABSENT = "absent"
    WAITING = "waiting"
    REACHING = "reaching"
    HOLDING = "holding"
    PULLING = "pulling"
    PRESSING = "pressing"  # the hand at the object pushes on it, without holding it
    TAKEN = "taken"
    GONE = "gone"


@dataclass
class ObjectProbe:
    """What the person sees of the object: where its handle is, how fast it moves, if lifted."""

    body_id: int
    grasp_point: Callable[[], FloatArray]  # world position of the part a person holds
    lifted: Callable[[], bool]


def elbow_position(
    shoulder: FloatArray, wrist: FloatArray, l_u: float, l_f: float
) -> FloatArray:
    """Elbow of a two-link arm from shoulder to wrist, bent downwards (the natural pose)."""
    d_vec = wrist - shoulder
    d = float(np.linalg.norm(d_vec))
    d = float(np.clip(d, abs(l_u - l_f) + 1e-6, l_u + l_f - 1e-6))
    down = np.array([0.0, 0.0, -1.0])
    norm = float(np.linalg.norm(d_vec))
    e = d_vec / norm if norm > 1e-9 else np.array([-1.0, 0.0, 0.0])
    n = down - e * float(down @ e)
    if np.linalg.norm(n) < 1e-6:
        n = np.cross(e, np.array([0.0, 1.0, 0.0]))
    n /= np.linalg.norm(n)
    a = np.arccos(np.clip((l_u**2 + d**2 - l_f**2) / (2 * l_u * d), -1.0, 1.0))
    return shoulder + l_u * (np.cos(a) * e + np.sin(a) * n)


class SimulatedPerson:
    """The person standing across the table, facing the robot (-x), right shoulder on +y."""

    def __init__(self, client: int, config: PersonConfig, table_top: float) -> None:
        self.client = client
        self.config = config
        cfg = config
        self.shoulder = np.array([cfg.standoff - 0.07, cfg.lateral + 0.18,
                                  table_top + cfg.shoulder_height])
        self.state = PersonState.ABSENT if cfg.behaviour == "absent" else PersonState.WAITING
        self._probe: ObjectProbe | None = None
        self._grip_cid: int | None = None
        self._still_since: float | None = None
        self._state_since = 0.0
        self._pull_dir = np.array([1.0, 0.0, 0.0])
        self._pull_start = np.zeros(3)
        self._home: FloatArray | None = None  # where a hand that took the object carries it
        self._gone_at: float | None = None
        self._move_at: float | None = None
        self._rail: int | None = None
        self.pulled = False
        self._pressed = False  # a pressing hand gave up: it does not reach again
        self.ever_held = False
        self.bodies: list[int] = []
        self.parts: dict[str, int] = {}
        """pybullet bodies of the person's parts, by name (for distance measurements)."""
        if self.state is PersonState.ABSENT:
            self.hand = -1
            return
        torso_c = np.array([cfg.standoff, cfg.lateral, table_top + cfg.shoulder_height - 0.25])
        torso = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.11, 0.2, 0.33],
                                       physicsClientId=client)
        torso_v = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.11, 0.2, 0.33],
                                      rgbaColor=[0.25, 0.35, 0.6, 1], physicsClientId=client)
        self.torso = p.createMultiBody(0, torso, torso_v, basePosition=torso_c.tolist(),
                                       physicsClientId=client)
        head_v = p.createVisualShape(p.GEOM_SPHERE, radius=0.1, rgbaColor=[0.9, 0.75, 0.6, 1],
                                     physicsClientId=client)
        # head and arm segments have shapes only for distance queries: they touch nothing
        head_c = p.createCollisionShape(p.GEOM_SPHERE, radius=0.1, physicsClientId=client)
        self.head = p.createMultiBody(0, head_c, head_v,
                                      basePosition=(torso_c + [0, 0, 0.45]).tolist(),
                                      physicsClientId=client)
        self.rest_hand = self.shoulder + np.array([-0.12, 0.02, -(cfg.upper_arm + cfg.forearm)])
        hand_c = p.createCollisionShape(p.GEOM_SPHERE, radius=0.035, physicsClientId=client)
        hand_v = p.createVisualShape(p.GEOM_SPHERE, radius=0.035, rgbaColor=[0.9, 0.75, 0.6, 1],
                                     physicsClientId=client)
        self.hand = p.createMultiBody(HAND_MASS, hand_c, hand_v,
                                      basePosition=self.rest_hand.tolist(),
                                      physicsClientId=client)
        # the hand touches nothing: contact with the object is the grasp constraint's job
        p.setCollisionFilterGroupMask(self.hand, -1, 0, 0, physicsClientId=client)
        self._drive = p.createConstraint(self.hand, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0],
                                         [0, 0, 0], self.rest_hand.tolist(),
                                         physicsClientId=client)
        p.changeConstraint(self._drive, self.rest_hand.tolist(), maxForce=60.0,
                           physicsClientId=client)
        self._target = self.rest_hand.copy()
        self._hold_point = self.rest_hand.copy()
        self._overload_since: float | None = None
        seg_v = [p.createVisualShape(p.GEOM_CAPSULE, radius=0.04 if i == 0 else 0.035,
                                     length=length, rgbaColor=[0.9, 0.75, 0.6, 1],
                                     physicsClientId=client)
                 for i, length in enumerate((cfg.upper_arm, cfg.forearm))]
        seg_c = [p.createCollisionShape(p.GEOM_CAPSULE, radius=0.04 if i == 0 else 0.035,
                                        height=length, physicsClientId=client)
                 for i, length in enumerate((cfg.upper_arm, cfg.forearm))]
        self._segments = [p.createMultiBody(0, c, v, physicsClientId=client)
                          for c, v in zip(seg_c, seg_v, strict=True)]
        for body in (self.head, *self._segments):
            p.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=client)
        self.bodies = [self.torso, self.head, self.hand, *self._segments]
        self.parts = {"torso": self.torso, "head": self.head, "upper arm": self._segments[0],
                      "forearm": self._segments[1], "hand": self.hand}
        self._update_segments()

    # ------------------------------------------------------------------------------------------
    def offer(self, probe: ObjectProbe) -> None:
        """Tell the person which object is being handed over (it watches it from now on)."""
        self._probe = probe

    @property
    def present(self) -> bool:
        return self.state not in (PersonState.ABSENT, PersonState.GONE)

    def hand_position(self) -> FloatArray:
        pos, _ = p.getBasePositionAndOrientation(self.hand, physicsClientId=self.client)
        return np.asarray(pos)

    def keypoints(self, stamp: float) -> HumanKeypoints:
        palm = self.hand_position()
        wrist = self._wrist(palm)
        elbow = elbow_position(self.shoulder, wrist, self.config.upper_arm, self.config.forearm)
        left = self.shoulder + np.array([0.0, -0.36, 0.0])
        head = self.shoulder + np.array([0.07, -0.18, 0.2])
        return HumanKeypoints(shoulder=self.shoulder.copy(), elbow=elbow, wrist=wrist, stamp=stamp,
                              left_shoulder=left, head=head)

    def holds(self) -> bool:
        return self._grip_cid is not None

    # ------------------------------------------------------------------------------------------
    def _wrist(self, palm: FloatArray) -> FloatArray:
        d = palm - self.shoulder
        reach = self.config.upper_arm + self.config.forearm
        dist = float(np.linalg.norm(d))
        wrist = palm - HAND_LENGTH * d / max(dist, 1e-9)
        # the arm cannot stretch further than its length: the palm leads by the hand's length
        if np.linalg.norm(wrist - self.shoulder) > reach:
            wrist = self.shoulder + reach * (wrist - self.shoulder) / np.linalg.norm(
                wrist - self.shoulder)
        return wrist

    def _update_segments(self) -> None:
        palm = self.hand_position()
        wrist = self._wrist(palm)
        elbow = elbow_position(self.shoulder, wrist, self.config.upper_arm, self.config.forearm)
        for body, a, b in ((self._segments[0], self.shoulder, elbow),
                           (self._segments[1], elbow, wrist)):
            mid = (a + b) / 2
            z = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
            # capsule along local z: rotate z onto the segment
            axis = np.cross([0.0, 0.0, 1.0], z)
            s = float(np.linalg.norm(axis))
            if s < 1e-9:
                quat = [0.0, 0.0, 0.0, 1.0]
            else:
                ang = float(np.arctan2(s, z[2]))
                axis = axis / s
                quat = [*(axis * np.sin(ang / 2)), float(np.cos(ang / 2))]
            p.resetBasePositionAndOrientation(body, mid.tolist(), quat,
                                              physicsClientId=self.client)

    def _drive_to(self, target: FloatArray, max_force: float) -> None:
        self._target = target
        p.changeConstraint(self._drive, target.tolist(), maxForce=max_force,
                           physicsClientId=self.client)

    def _lead_to(self, goal: FloatArray, step: float) -> None:
        """Move the hand's drive target towards ``goal`` by at most ``step`` m."""
        lead = goal - self._target
        n = float(np.linalg.norm(lead))
        if n > 1e-9:
            self._drive_to(self._target + lead / n * min(n, step), 60.0)

    def _set_state(self, state: PersonState, now: float) -> None:
        self.state = state
        self._state_since = now

    def _close_hand(self) -> None:
        assert self._probe is not None
        hp, hq = p.getBasePositionAndOrientation(self.hand, physicsClientId=self.client)
        op, oq = p.getBasePositionAndOrientation(self._probe.body_id, physicsClientId=self.client)
        inv_p, inv_q = p.invertTransform(hp, hq)
        rel_p, rel_q = p.multiplyTransforms(inv_p, inv_q, op, oq)
        self._grip_cid = p.createConstraint(self.hand, -1, self._probe.body_id, -1, p.JOINT_FIXED,
                                            [0, 0, 0], rel_p, [0, 0, 0], rel_q, [0, 0, 0, 1],
                                            physicsClientId=self.client)
        p.changeConstraint(self._grip_cid, maxForce=self.config.grip_limit * 3,
                           physicsClientId=self.client)
        self.ever_held = True

    def _drop_rail(self) -> None:
        if self._rail is not None:
            p.removeConstraint(self._rail, physicsClientId=self.client)
            self._rail = None

    def _let_go(self) -> None:
        self._drop_rail()
        if self._grip_cid is not None:
            p.removeConstraint(self._grip_cid, physicsClientId=self.client)
            self._grip_cid = None

    def _grip_load(self) -> float:
        if self._grip_cid is None:
            return 0.0
        f = p.getConstraintState(self._grip_cid, physicsClientId=self.client)
        return float(np.linalg.norm(f[:3]))

    def _overloaded(self, limit: float, now: float, hold: float = OVERLOAD_TIME) -> bool:
        """The grip has carried more than ``limit`` (N) for ``hold`` s: a firm hand rides out
        the jolt of the fingers letting go, not a sustained tug."""
        if self._grip_load() <= limit:
            self._overload_since = None
            return False
        if self._overload_since is None:
            self._overload_since = now
        return now - self._overload_since >= hold

    def update(self, now: float, dt: float) -> None:
        """Advance the script by one simulation step of ``dt`` seconds."""
        if self.hand < 0:
            return
        # the hand's weight is the person's business, not the sensor's
        p.applyExternalForce(self.hand, -1, [0, 0, HAND_MASS * 9.81], self.hand_position().tolist(),
                             p.WORLD_FRAME, physicsClientId=self.client)
        cfg = self.config
        probe = self._probe
        if self.state is PersonState.WAITING and probe is not None and not self._pressed:
            if cfg.behaviour == "moves_hand" and probe.lifted():
                # the waiting hand moves aside while the object is on its way
                self._move_at = self._move_at or now + cfg.move_hand_after
                if now >= self._move_at:
                    self._lead_to(self.rest_hand + np.asarray(cfg.hand_shift, float),
                                  cfg.reach_speed * dt)
            if cfg.behaviour == "walk_away" and probe.lifted():
                self._gone_at = self._gone_at or now + cfg.walk_away_after
                if now >= self._gone_at:
                    self._walk_away(now)
                    return
            gp = probe.grasp_point()
            v, _ = p.getBaseVelocity(probe.body_id, physicsClientId=self.client)
            reachable = np.linalg.norm(gp - self.shoulder) < cfg.upper_arm + cfg.forearm + 0.06
            if cfg.behaviour == "early_pull" and probe.lifted() and reachable:
                # an impatient person grabs the object on its way, before the arm stops
                self._set_state(PersonState.REACHING, now)
            elif probe.lifted() and reachable and np.linalg.norm(v) < 0.02:
                self._still_since = self._still_since if self._still_since is not None else now
                if now - self._still_since > 0.3 and cfg.behaviour != "walk_away":
                    self._set_state(PersonState.REACHING, now)
            else:
                self._still_since = None
        elif self.state is PersonState.REACHING and probe is not None:
            gp = probe.grasp_point()
            hand = self.hand_position()
            err = gp - hand
            dist = float(np.linalg.norm(err))
            if dist < GRASP_RADIUS and cfg.behaviour in ("pushes", "lifts"):
                # the hand rests on the object and presses on it, never closing
                self._set_state(PersonState.PRESSING, now)
            elif dist < GRASP_RADIUS:
                self._close_hand()
                # a hand that will not take the object rests on it, relaxed: it neither pulls
                # nor carries the object's weight, and it cannot be dragged far
                passive = cfg.behaviour == "never_pull"
                self._drive_to(hand, cfg.passive_hold if passive else 60.0)
                self._hold_point = hand
                self._set_state(PersonState.HOLDING, now)
            else:
                # the target leads the hand towards the part at the reaching speed
                self._lead_to(gp, cfg.reach_speed * dt)
        elif self.state is PersonState.HOLDING:
            # a hand that is not going to take the object yields as soon as it is tugged
            passive = cfg.behaviour == "never_pull"
            limit = cfg.passive_grip if passive else cfg.grip_limit
            dragged = float(np.linalg.norm(self.hand_position() - self._hold_point))
            # a relaxed hand yields at once
            hold = 0.0 if passive else OVERLOAD_TIME
            if self._overloaded(limit, now, hold) or (passive and dragged > PASSIVE_DRAG):
                self._release_and_rest(now)
            elif (cfg.behaviour != "never_pull" and cfg.pull_force > 0
                  and now - self._state_since > 0.3):
                hand = self.hand_position()
                d = self.shoulder - hand
                d[2] = 0.0
                self._pull_dir = d / max(np.linalg.norm(d), 1e-9)
                self._drive_to(hand + 0.2 * self._pull_dir, 0.5)
                self._pull_start = hand
                # a pulling hand gives way along its pull only: across it, it holds firm
                # (a 12 N drive alone let the fingers drag the object sideways)
                self._rail = p.createConstraint(
                    self.hand, -1, -1, -1, p.JOINT_PRISMATIC, self._pull_dir.tolist(),
                    [0, 0, 0], hand.tolist(), physicsClientId=self.client)
                p.changeConstraint(self._rail, maxForce=RAIL_FORCE, physicsClientId=self.client)
                self.pulled = True
                self._set_state(PersonState.PULLING, now)
        elif self.state is PersonState.PRESSING and probe is not None:
            gp = probe.grasp_point()
            # the hand follows the part at a person's speed, not at whatever speed it goes
            self._lead_to(gp, cfg.reach_speed * dt)
            if now - self._state_since > PRESS_TIME or \
                    np.linalg.norm(gp - self.hand_position()) > PRESS_CONTACT:
                # they give up (or lost touch) and keep their hand to themselves from now on
                self._pressed = True
                self._release_and_rest(now)
                self._update_segments()
                return
            if cfg.behaviour == "lifts":
                direction = np.array([0.0, 0.0, 1.0])
            else:  # towards the arm, away from the person's body
                direction = gp - self.shoulder
                direction[2] = 0.0
                direction = direction / max(float(np.linalg.norm(direction)), 1e-9)
            ramp = min(1.0, (now - self._state_since) / PULL_RAMP)
            # a palm pushes only what it keeps up with: a part that comes free and moves off
            # along the push faster than a hand can follow is no longer pushed (a force
            # applied whatever the part's speed threw a freed wrench off at 2.9 m/s)
            v, _ = p.getBaseVelocity(probe.body_id, physicsClientId=self.client)
            if float(np.dot(v, direction)) < cfg.reach_speed:
                p.applyExternalForce(probe.body_id, -1,
                                     (cfg.push_force * ramp * direction).tolist(), gp.tolist(),
                                     p.WORLD_FRAME, physicsClientId=self.client)
        elif self.state is PersonState.PULLING:
            # people ramp their pull up over about half a second rather than jerk
            ramp = min(1.0, (now - self._state_since) / PULL_RAMP)
            self._drive_to(self._target, max(cfg.pull_force * ramp, 0.5))
            if self._overloaded(cfg.grip_limit, now):
                self._release_and_rest(now)
            elif np.linalg.norm(self.hand_position() - self._pull_start) > 0.08:
                # the object came free of the gripper: carry it home, towards the body
                # first, clear of the opened fingers, at a person's speed (a drive straight to
                # the goal swung hand and object at up to 3 m/s, yanking an arm they touched)
                self._drop_rail()
                self._home = self._pull_start + 0.25 * self._pull_dir
                self._drive_to(self.hand_position(), 60.0)
                self._set_state(PersonState.TAKEN, now)
        elif self.state is PersonState.TAKEN and self._home is not None:
            self._lead_to(self._home, cfg.reach_speed * dt)
        self._update_segments()

    def _release_and_rest(self, now: float) -> None:
        self._let_go()
        self._drive_to(self.rest_hand, 60.0)
        self._set_state(PersonState.WAITING, now)
        self._probe = None  # it will not try again

    def _walk_away(self, now: float) -> None:
        self._let_go()
        for b in self.bodies:
            pos, q = p.getBasePositionAndOrientation(b, physicsClientId=self.client)
            p.resetBasePositionAndOrientation(b, [pos[0] + 3.0, pos[1], pos[2]], q,
                                              physicsClientId=self.client)
        self.shoulder = self.shoulder + np.array([3.0, 0.0, 0.0])
        self._drive_to(self.hand_position(), 60.0)
        self._set_state(PersonState.GONE, now)
