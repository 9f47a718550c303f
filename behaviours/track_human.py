"""Track human: wait for a person in view and keep their right-arm keypoints."""

from __future__ import annotations

from py_trees.common import Status

from behaviours.common import HandoverLeaf

MIN_SEGMENT = 0.10  # m: shorter arm segments are a tracking error, not a person


class TrackHuman(HandoverLeaf):
    """Waits, bounded, for the receiving person in view and keeps their right-arm keypoints."""

    writes = ("person",)

    def initialise(self) -> None:
        self._t0: float | None = None

    def step(self) -> Status:
        now = self.platform.now()
        if self._t0 is None:
            self._t0 = now
        for person in self.platform.people():
            if min(person.upper_arm_length, person.forearm_length) >= MIN_SEGMENT:
                self.bb.person = person
                self.scene.set_person(person)
                self.feedback_message = (
                    f"arm {person.upper_arm_length:.2f} + {person.forearm_length:.2f} m"
                )
                return Status.SUCCESS
        if now - self._t0 > self.config.tree.person_timeout:
            return self.fail(f"no person in view for {self.config.tree.person_timeout:.0f} s")
        self.feedback_message = "waiting for a person"
        return Status.RUNNING
