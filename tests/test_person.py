import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from executive.sim.person import elbow_position


@settings(max_examples=80, deadline=None)
@given(st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))
def test_elbow_keeps_segment_lengths(offset):
    shoulder = np.array([1.0, 0.2, 0.6])
    wrist = shoulder + np.asarray(offset)
    lu, lf = 0.30, 0.26
    d = np.linalg.norm(offset)
    elbow = elbow_position(shoulder, wrist, lu, lf)
    assert abs(np.linalg.norm(elbow - shoulder) - lu) < 1e-6
    if abs(lu - lf) + 1e-3 < d < lu + lf - 1e-3:
        assert abs(np.linalg.norm(wrist - elbow) - lf) < 1e-6


def test_elbow_bends_down():
    shoulder = np.array([1.0, 0.2, 0.6])
    wrist = shoulder + np.array([-0.4, 0.0, 0.0])
    elbow = elbow_position(shoulder, wrist, 0.3, 0.26)
    assert elbow[2] < shoulder[2]


def test_a_grip_rides_out_a_jolt_but_not_a_sustained_overload() -> None:
    from executive.sim.person import OVERLOAD_TIME, SimulatedPerson

    person = SimulatedPerson.__new__(SimulatedPerson)  # the timing logic alone, no world
    person._overload_since = None
    loads = iter([80.0, 80.0, 5.0, 80.0, 80.0, 80.0, 80.0])
    person._grip_load = lambda: next(loads)  # type: ignore[method-assign]
    dt = OVERLOAD_TIME / 3
    verdicts = [person._overloaded(60.0, k * dt) for k in range(7)]
    # a jolt of two steps is forgiven; four steps over the limit (>= OVERLOAD_TIME) are not
    assert verdicts == [False, False, False, False, False, False, True]


@pytest.mark.integration
def test_a_pressing_palm_pushes_a_held_part_but_does_not_throw_a_freed_one() -> None:
    """A pushing person's palm presses on a part held in place (the constraint carries the
    push); once the part comes free, the palm pushes it only while it keeps up at a person's
    speed, so the part is not thrown off (a push applied whatever the part's speed threw a
    freed wrench at 2.9 m/s)."""
    from executive.config import PersonConfig
    from executive.sim.bullet import pybullet as p
    from executive.sim.person import ObjectProbe, PersonState, SimulatedPerson

    client = p.connect(p.DIRECT)
    try:
        dt = 1.0 / 240.0
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setTimeStep(dt, physicsClientId=client)
        cfg = PersonConfig(behaviour="pushes", push_force=12.0)
        person = SimulatedPerson(client, cfg, table_top=0.0)
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.02, 0.02, 0.02],
                                       physicsClientId=client)
        start = [0.70, 0.10, 0.35]
        box = p.createMultiBody(0.5, shape, basePosition=start, physicsClientId=client)
        held = p.createConstraint(box, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], start,
                                  physicsClientId=client)
        p.changeConstraint(held, start, maxForce=500.0, physicsClientId=client)

        def centre() -> np.ndarray:
            return np.asarray(p.getBasePositionAndOrientation(box, physicsClientId=client)[0])

        person.offer(ObjectProbe(box, centre, lambda: True))
        t = 0.0
        pressing_since = None
        while t < 4.0 and (pressing_since is None or t - pressing_since < 1.0):
            person.update(t, dt)
            p.stepSimulation(physicsClientId=client)
            t += dt
            if pressing_since is None and person.state is PersonState.PRESSING:
                pressing_since = t
        assert pressing_since is not None, person.state
        push = np.asarray(p.getConstraintState(held, physicsClientId=client)[:3])
        horizontal = float(np.linalg.norm(push[:2]))
        assert 9.0 < horizontal < 15.0, push  # the held part carries the palm's push

        direction = centre() - person.shoulder
        direction[2] = 0.0
        direction /= np.linalg.norm(direction)
        p.removeConstraint(held, physicsClientId=client)
        fastest = 0.0
        for _ in range(240):
            person.update(t, dt)
            p.stepSimulation(physicsClientId=client)
            t += dt
            v = np.asarray(p.getBaseVelocity(box, physicsClientId=client)[0])
            fastest = max(fastest, float(v @ direction))
        # at most one step's push (12 N / 0.5 kg * dt = 0.1 m/s) past the hand's speed
        assert fastest < cfg.reach_speed + 0.15, fastest
    finally:
        p.disconnect(physicsClientId=client)


@pytest.mark.integration
def test_a_hand_that_took_the_object_carries_it_home_at_a_persons_speed() -> None:
    """Once the object comes free of the gripper, the hand carries it towards the body at the
    person's speed (a drive straight to the goal swung hand and object at up to 3 m/s, yanking
    an arm they touched on its way back)."""
    from executive.config import PersonConfig
    from executive.sim.bullet import pybullet as p
    from executive.sim.person import ObjectProbe, PersonState, SimulatedPerson

    client = p.connect(p.DIRECT)
    try:
        dt = 1.0 / 240.0
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setTimeStep(dt, physicsClientId=client)
        cfg = PersonConfig(behaviour="cooperative")
        person = SimulatedPerson(client, cfg, table_top=0.0)
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.02, 0.02, 0.02],
                                       physicsClientId=client)
        start = [0.70, 0.10, 0.35]
        box = p.createMultiBody(0.3, shape, basePosition=start, physicsClientId=client)
        gripper = p.createConstraint(box, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                     start, physicsClientId=client)
        p.changeConstraint(gripper, start, maxForce=500.0, physicsClientId=client)

        def centre() -> np.ndarray:
            return np.asarray(p.getBasePositionAndOrientation(box, physicsClientId=client)[0])

        person.offer(ObjectProbe(box, centre, lambda: True))
        t = 0.0
        while t < 8.0 and person.state is not PersonState.PULLING:
            person.update(t, dt)
            p.stepSimulation(physicsClientId=client)
            t += dt
        assert person.state is PersonState.PULLING, person.state
        p.removeConstraint(gripper, physicsClientId=client)  # the fingers open
        peak, carry, last, taken_at = 0.0, 0.0, person.hand_position(), None
        for _ in range(480):
            person.update(t, dt)
            p.stepSimulation(physicsClientId=client)
            t += dt
            if person.state is PersonState.TAKEN:
                taken_at = t if taken_at is None else taken_at
                speed = float(np.linalg.norm(person.hand_position() - last)) / dt
                peak = max(peak, speed)
                if t - taken_at > 0.2:  # the pull's own momentum has died out
                    carry = max(carry, speed)
            last = person.hand_position()
        assert person.state is PersonState.TAKEN and person.holds()
        assert peak < 1.0, peak
        assert carry < cfg.reach_speed + 0.1, carry
    finally:
        p.disconnect(physicsClientId=client)
