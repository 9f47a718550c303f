"""The Robotiq 2F-85 on the Gen3's wrist: position commands and the opening read back.

``Base.SendGripperCommand`` in GRIPPER_POSITION mode, relative position 0 (open) or 1
(closed); the Robotiq stops on the object and holds it. The opening is taken as linear in
the reported position (85 mm open at 0 %, 0 at 100 %).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from executive.gen3.conversion import (
    gripper_percent_to_width,
    gripper_position_to_width,
    gripper_width_to_position,
)
from executive.gen3.feedback import GRIPPER_WINDOW, Measured
from executive.gen3.kortex import KortexModules
from executive.gen3.link import KortexLink
from executive.platform import GripperState, PlatformError

GRIPPER_MOVING = 0.005  # relative position change within GRIPPER_WINDOW: still moving
GRIPPER_START = 0.1  # s after a command the gripper counts as moving before it shows it
FINGER_ID = 1  # Kinova's Python example addresses the 2F-85's single finger as 1


class Gripper:
    """Commands to the gripper and its state (the caller holds the platform lock).

    Parameters
    ----------
    kortex
        The ``kortex_api`` modules (or a stand-in).
    link
        The connection the commands are sent on.
    clock
        Time source [s]: stamps the commands.

    Attributes
    ----------
    closing
        True after `close`, False after `open`.
    command_at
        When the last command was sent [s] (-inf before the first).
    """

    def __init__(self, kortex: KortexModules, link: KortexLink,
                 clock: Callable[[], float]) -> None:
        self._k = kortex
        self._link = link
        self._clock = clock
        self.closing = False
        self.command_at = -np.inf

    def _command(self, value: float, what: str) -> None:
        pb = self._k.Base_pb2
        cmd = pb.GripperCommand()
        cmd.mode = pb.GRIPPER_POSITION
        finger = cmd.gripper.finger.add()
        finger.finger_identifier = FINGER_ID
        finger.value = float(value)
        self._link.call(what, "SendGripperCommand", cmd)
        self.command_at = self._clock()

    def open(self, width: float | None = None) -> None:
        """Command the open position, or the one ``width`` apart (m).

        Raises
        ------
        ConversionError
            On a width outside the stroke.
        """
        position = 0.0 if width is None else gripper_width_to_position(width)
        self._command(position, "opening the gripper")
        self.closing = False

    def close(self) -> None:
        """Command the fully closed position."""
        self._command(1.0, "closing the gripper")
        self.closing = True

    def state(self, m: Measured, history: Iterable[tuple[float, float]]) -> GripperState:
        """The gripper at reading ``m``, given the recent (stamp, relative position)
        readings ``history``.

        Raises
        ------
        PlatformError
            When ``m`` has no gripper motor and the arm reports no gripper either.
        """
        position = m.gripper
        if position is None:
            req = self._k.Base_pb2.GripperRequest()
            req.mode = self._k.Base_pb2.GRIPPER_POSITION
            reply = self._link.call("reading the gripper", "GetMeasuredGripperMovement", req)
            fingers = list(reply.finger)
            if not fingers:
                raise PlatformError("the arm reports no gripper")
            width = gripper_position_to_width(fingers[0].value)
            moving = m.t - self.command_at < GRIPPER_START
        else:
            width = gripper_percent_to_width(100.0 * position)
            recent = [g for t, g in history if m.t - t <= GRIPPER_WINDOW]
            changed = bool(recent) and max(abs(g - position) for g in recent) > \
                GRIPPER_MOVING
            moving = changed or m.t - self.command_at < GRIPPER_START
        return GripperState(width=width, closing=self.closing, moving=moving)


__all__ = ["FINGER_ID", "GRIPPER_MOVING", "GRIPPER_START", "Gripper"]
