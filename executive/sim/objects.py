"""Household object library for the handover simulation.

Every object is a rigid assembly of labelled primitive parts (box, cylinder, sphere). Each part
becomes its own URDF link, joined to the first part (the base link) by a fixed joint, so the
simulation can tell which region of the object a person holds ("human") and which region is left
for the robot ("robot").

Conventions
-----------
* Lengths in metres, masses in kilograms, angles in radians.
* Object frame: z up, origin on the support plane (z = 0 is the table surface when the object
  rests as designed) directly below the object's centre of mass, +x along the object's long
  axis (tools point their working end to +x unless noted).
* Box sizes are full extents (x, y, z); a cylinder is (radius, length) along its local z; a
  sphere is (radius,).
* Every design gives the robot a part that a parallel-jaw gripper (85 mm stroke, 20 mm pads,
  finger tips 5 mm below the grasp point) can take from above: at most ~65 mm across, centred
  at least 12 mm above the table and at least 25 mm long. Thin real parts (knife blade,
  spatula head, wrench jaws, toothbrush bristles, paintbrush ferrule, spoon bowl) are thicker
  or raised compared to the real object to meet that; each builder says how.
* Parts that lie on the table are boxes, so nothing rolls; the only lying cylinders (screwdriver
  shaft, flashlight head) are fixed to a box.
* Colours are natural (wood, steel, plastic), never a code for the label.
"""

from __future__ import annotations

import math
import tempfile
import uuid
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal
from xml.sax.saxutils import quoteattr

import numpy as np
import pybullet as p

from executive.sim.object_sets import ExternalObject, HumanBox

__all__ = [
    "CATEGORIES",
    "HUMAN_PART_OF",
    "ObjectModel",
    "Part",
    "SpawnedObject",
    "UnknownObjectError",
    "human_link_indices",
    "human_region_centroid",
    "instances_of",
    "make_object",
    "object_urdf",
    "robot_link_indices",
    "base_link_pose",
    "settle_until_rest",
    "spawn_external",
    "spawn_object",
]

Shape = Literal["box", "cylinder", "sphere"]
Label = Literal["human", "robot"]
RGBA = tuple[float, float, float, float]

# Friction set on every link after loading (the URDF <contact> tags are not applied reliably).
LATERAL_FRICTION = 1.0
SPINNING_FRICTION = 0.005
ROLLING_FRICTION = 0.0

SPAWN_CLEARANCE = 0.002  # m, drop height above the support so the object starts out of contact
SETTLED_SPEED = 0.01  # m/s, fastest link speed that still counts as at rest
TIP_TOLERANCE = math.radians(5.0)  # rad, tilt from the designed resting pose that counts as tipped
SLIDE_TOLERANCE = 0.02  # m, horizontal drift while settling that counts as unexpected
FALL_TOLERANCE = 0.01  # m, lowest point below the support that counts as fallen off
# External objects rest the way they really rest (`settle_until_rest`): stepped until still,
# within a bound, and kept in the pose they came to rest in.
REST_SPEED = 0.005  # m/s, fastest link speed that counts as still
REST_SPIN = 0.05  # rad/s, fastest turning that counts as still
REST_HOLD = 0.25  # s, how long it must stay still to have come to rest
REST_SLOW_SHARE = 0.75  # of the steps in that time slow enough: one-step solver jitter passes
NUDGE_SAME = math.radians(0.5)  # rad, back within this of where it first rested after a nudge
_NUDGE_AXIS = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)  # horizontal; nudged at REST_SPIN
REST_BOUND = 3.0  # s, simulated time it may take
EXPLODE_SPEED = 5.0  # m/s, a link faster than this after a 2 mm drop means the physics blew up
SUPPORT_MATCH = 0.005  # m, a fixed box whose top is this close to the support height is the table

# Natural material colours.
_WOOD: RGBA = (0.63, 0.44, 0.26, 1.0)
_DARK_WOOD: RGBA = (0.40, 0.26, 0.15, 1.0)
_STEEL: RGBA = (0.74, 0.75, 0.77, 1.0)
_DARK_STEEL: RGBA = (0.36, 0.37, 0.39, 1.0)
_CAST_IRON: RGBA = (0.16, 0.16, 0.17, 1.0)
_BLACK_PLASTIC: RGBA = (0.08, 0.08, 0.09, 1.0)
_RED_PLASTIC: RGBA = (0.78, 0.12, 0.10, 1.0)
_YELLOW_PLASTIC: RGBA = (0.92, 0.76, 0.12, 1.0)
_ORANGE_PLASTIC: RGBA = (0.95, 0.45, 0.08, 1.0)
_BLUE_PLASTIC: RGBA = (0.15, 0.35, 0.75, 1.0)
_GREEN_PLASTIC: RGBA = (0.20, 0.60, 0.30, 1.0)
_WHITE_CERAMIC: RGBA = (0.94, 0.93, 0.89, 1.0)
_BLUE_CERAMIC: RGBA = (0.25, 0.40, 0.62, 1.0)
_CLEAR_PET: RGBA = (0.72, 0.86, 0.95, 0.55)
_GREEN_GLASS: RGBA = (0.18, 0.42, 0.22, 0.85)
_CORK: RGBA = (0.76, 0.60, 0.42, 1.0)
_WHITE_BRISTLE: RGBA = (0.96, 0.96, 0.96, 1.0)
_TAN_BRISTLE: RGBA = (0.80, 0.68, 0.48, 1.0)
_SILICONE_RED: RGBA = (0.70, 0.15, 0.15, 1.0)


class UnknownObjectError(ValueError):
    """Raised for an object category that the library does not know."""


@dataclass(frozen=True)
class Part:
    """One primitive part of an object; it becomes one URDF link.

    Parameters
    ----------
    name
        Link name, unique within the object.
    shape
        ``"box"``, ``"cylinder"`` or ``"sphere"``.
    size
        Box: full extents (x, y, z) in m; cylinder: (radius, length) in m along its local z;
        sphere: (radius,) in m.
    xyz, rpy
        Pose of the part's centre in the object frame (m, rad; fixed-axis roll-pitch-yaw).
    mass
        Mass in kg; the part's inertia is the primitive's own about its centre.
    label
        ``"human"`` for the region a person grasps, ``"robot"`` for the rest.
    rgba
        Visual colour, components in [0, 1].
    """

    name: str
    shape: Shape
    size: tuple[float, ...]
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    mass: float
    label: Label
    rgba: RGBA

    def __post_init__(self) -> None:
        expected = {"box": 3, "cylinder": 2, "sphere": 1}
        if self.shape not in expected:
            raise ValueError(f"part {self.name!r}: unknown shape {self.shape!r}")
        if len(self.size) != expected[self.shape] or min(self.size) <= 0.0:
            raise ValueError(
                f"part {self.name!r}: a {self.shape} needs {expected[self.shape]} positive "
                f"size values, got {self.size}"
            )
        if self.label not in ("human", "robot"):
            raise ValueError(f"part {self.name!r}: label must be 'human' or 'robot'")
        if not self.mass > 0.0:
            raise ValueError(f"part {self.name!r}: mass must be positive, got {self.mass}")
        if len(self.rgba) != 4 or not all(0.0 <= c <= 1.0 for c in self.rgba):
            raise ValueError(f"part {self.name!r}: rgba must be 4 values in [0, 1]")

    @property
    def inertia_diagonal(self) -> tuple[float, float, float]:
        """Principal moments (ixx, iyy, izz) about the part's centre in its own frame, kg m^2."""
        m = self.mass
        if self.shape == "box":
            a, b, c = self.size
            return (m * (b * b + c * c) / 12.0, m * (a * a + c * c) / 12.0,
                    m * (a * a + b * b) / 12.0)
        if self.shape == "cylinder":
            r, h = self.size
            i_side = m * (3.0 * r * r + h * h) / 12.0
            return (i_side, i_side, m * r * r / 2.0)
        r = self.size[0]
        i = 0.4 * m * r * r
        return (i, i, i)


@dataclass(frozen=True)
class ObjectModel:
    """A household object: a category, an instance number and its labelled parts."""

    category: str
    instance: int
    parts: tuple[Part, ...]

    def __post_init__(self) -> None:
        if not self.parts:
            raise ValueError("an object needs at least one part")
        names = [part.name for part in self.parts]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.category}: part names must be unique, got {names}")

    @property
    def mass(self) -> float:
        """Total mass in kg."""
        return float(sum(part.mass for part in self.parts))

    @property
    def name(self) -> str:
        """``"<category>_<instance>"``, also the URDF robot name."""
        return f"{self.category}_{self.instance}"

    @property
    def human_parts(self) -> tuple[Part, ...]:
        """Parts a person grasps."""
        return tuple(part for part in self.parts if part.label == "human")

    @property
    def robot_parts(self) -> tuple[Part, ...]:
        """Parts left for the robot."""
        return tuple(part for part in self.parts if part.label == "robot")

    def part(self, name: str) -> Part:
        """Return the part called ``name``; raises KeyError if there is none."""
        for candidate in self.parts:
            if candidate.name == name:
                return candidate
        raise KeyError(f"{self.name} has no part {name!r}")


# --------------------------------------------------------------------------------------------
# Part helpers
# --------------------------------------------------------------------------------------------

_ZERO = (0.0, 0.0, 0.0)


def _box(name: str, size: tuple[float, float, float], xyz: tuple[float, float, float],
         mass: float, label: Label, rgba: RGBA,
         rpy: tuple[float, float, float] = _ZERO) -> Part:
    return Part(name, "box", tuple(size), xyz, rpy, mass, label, rgba)


def _resting_box(name: str, size: tuple[float, float, float], x: float, y: float, mass: float,
                 label: Label, rgba: RGBA, yaw: float = 0.0) -> Part:
    """Axis-aligned (up to yaw) box whose bottom face lies on the table."""
    return _box(name, size, (x, y, size[2] / 2.0), mass, label, rgba, (0.0, 0.0, yaw))


def _upright_cylinder(name: str, radius: float, length: float, x: float, y: float, z0: float,
                      mass: float, label: Label, rgba: RGBA) -> Part:
    """Vertical cylinder whose bottom face is at height ``z0``."""
    return Part(name, "cylinder", (radius, length), (x, y, z0 + length / 2.0), _ZERO, mass,
                label, rgba)


def _side_handle(prefix: str, x_attach: float, z_low: float, z_high: float, reach: float,
                 bar: float, width: float, mass: float, rgba: RGBA) -> list[Part]:
    """Loop handle on the +x side of a vertical body: two struts and a vertical grip.

    ``x_attach`` is the body surface; the struts start 3 mm inside it so the parts overlap.
    """
    overlap = 0.003
    strut_len = reach + overlap
    grip_len = z_high - z_low
    total_len = 2.0 * strut_len + grip_len
    x_strut = x_attach - overlap + strut_len / 2.0
    x_grip = x_attach + reach + bar / 2.0
    return [
        _box(f"{prefix}_upper", (strut_len, width, bar), (x_strut, 0.0, z_high - bar / 2.0),
             mass * strut_len / total_len, "human", rgba),
        _box(f"{prefix}_grip", (bar, width, grip_len), (x_grip, 0.0, (z_low + z_high) / 2.0),
             mass * grip_len / total_len, "human", rgba),
        _box(f"{prefix}_lower", (strut_len, width, bar), (x_strut, 0.0, z_low + bar / 2.0),
             mass * strut_len / total_len, "human", rgba),
    ]


def _ring(prefix: str, centre_xy: tuple[float, float], outer_x: float, outer_y: float,
          bar: float, thickness: float, mass: float, label: Label, rgba: RGBA) -> list[Part]:
    """Rectangular ring of four boxes lying flat on the table (a finger loop)."""
    cx, cy = centre_xy
    side_len = outer_y - 2.0 * bar
    total_len = 2.0 * outer_x + 2.0 * side_len
    m_end = mass * outer_x / total_len
    m_side = mass * side_len / total_len
    return [
        _resting_box(f"{prefix}_front", (bar, outer_y, thickness),
                     cx + outer_x / 2.0 - bar / 2.0, cy, m_end, label, rgba),
        _resting_box(f"{prefix}_back", (bar, outer_y, thickness),
                     cx - outer_x / 2.0 + bar / 2.0, cy, m_end, label, rgba),
        _resting_box(f"{prefix}_left", (outer_x - 2.0 * bar, bar, thickness),
                     cx, cy + outer_y / 2.0 - bar / 2.0, m_side, label, rgba),
        _resting_box(f"{prefix}_right", (outer_x - 2.0 * bar, bar, thickness),
                     cx, cy - outer_y / 2.0 + bar / 2.0, m_side, label, rgba),
    ]


def _sloping_bar_pitch(start_z: float, length: float, thickness: float) -> float:
    """Pitch (rad) at which a bar starting at centre-line height ``start_z`` and descending
    along +x touches the table with its far bottom edge: z0 - L sin(t) - (T/2) cos(t) = 0."""
    lo, hi = 0.0, math.pi / 2.0
    for _ in range(80):  # bisection; the left side is monotonic on [0, pi/2]
        mid = 0.5 * (lo + hi)
        if start_z - length * math.sin(mid) - 0.5 * thickness * math.cos(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------------------------
# Category builders. Each takes one instance's parameters and returns the parts in an
# arbitrary horizontal placement; make_object recentres them under the centre of mass.
# --------------------------------------------------------------------------------------------


def _build_mug(r: float, h: float, m_body: float, reach: float, m_handle: float,
               body_rgba: RGBA) -> list[Part]:
    """Mug: solid upright body (robot, <= 65 mm across) and a side loop handle (human).

    The hollow body is modelled solid; the robot grasps it across its diameter.
    """
    parts = [_upright_cylinder("body", r, h, 0.0, 0.0, 0.0, m_body, "robot", body_rgba)]
    parts += _side_handle("handle", r, 0.22 * h, 0.82 * h, reach, 0.009, 0.014, m_handle,
                          body_rgba)
    return parts


def _build_knife(handle: tuple[float, float, float], m_handle: float,
                 blade: tuple[float, float, float], m_blade: float,
                 handle_rgba: RGBA) -> list[Part]:
    """Knife lying on its spine-down edge: handle box (human) and blade box (robot).

    The blade stands on its edge (8 mm thick instead of ~2 mm) so it is tall enough to be
    grasped across its thickness from above, and the blade and handle both rest on the table.
    """
    return [
        _resting_box("handle", handle, 0.0, 0.0, m_handle, "human", handle_rgba),
        _resting_box("blade", blade, handle[0] / 2.0 + blade[0] / 2.0, 0.0, m_blade, "robot",
                     _STEEL),
    ]


def _build_screwdriver(handle: tuple[float, float, float], m_handle: float, r_shaft: float,
                       l_shaft: float, m_shaft: float, handle_rgba: RGBA) -> list[Part]:
    """Screwdriver: square-section handle box (human) and a round steel shaft (robot).

    The shaft sits on the handle's centre line, so it is held above the table at the handle's
    mid-height (>= 12 mm); the handle is heavy enough to carry the cantilever.
    """
    z_axis = handle[2] / 2.0
    return [
        _resting_box("handle", handle, 0.0, 0.0, m_handle, "human", handle_rgba),
        Part("shaft", "cylinder", (r_shaft, l_shaft), (handle[0] / 2.0 + l_shaft / 2.0, 0.0,
             z_axis), (0.0, math.pi / 2.0, 0.0), m_shaft, "robot", _STEEL),
    ]


def _build_hammer(head: tuple[float, float, float], m_head: float,
                  handle: tuple[float, float, float], m_handle: float,
                  handle_rgba: RGBA) -> list[Part]:
    """Hammer lying flat: steel head box (robot, grasped across its face-to-face width)
    and a handle box (human); both rest on the table."""
    return [
        _resting_box("head", head, 0.0, 0.0, m_head, "robot", _DARK_STEEL),
        _resting_box("handle", handle, -head[0] / 2.0 - handle[0] / 2.0 + 0.002, 0.0, m_handle,
                     "human", handle_rgba),
    ]


def _build_spatula(handle: tuple[float, float, float], m_handle: float,
                   head: tuple[float, float, float], m_head: float, rgba: RGBA) -> list[Part]:
    """Spatula: handle box (human) and a flat head (robot).

    The head is 9-10 mm thick (real: ~2 mm) and mounted at the handle's mid-height, so it
    is held clear of the table and can be grasped across its width from above.
    """
    return [
        _resting_box("handle", handle, 0.0, 0.0, m_handle, "human", rgba),
        _box("head", head, (handle[0] / 2.0 + head[0] / 2.0 - 0.003, 0.0, handle[2] / 2.0),
             m_head, "robot", rgba),
    ]


def _build_spoon(r_bowl: float, h_bowl: float, m_bowl: float,
                 handle: tuple[float, float, float], m_handle: float, rgba: RGBA) -> list[Part]:
    """Spoon: bowl (robot) modelled as a solid disc 26 mm tall so it can be grasped above the
    table, and a flat handle box (human); both rest on the table."""
    return [
        _upright_cylinder("bowl", r_bowl, h_bowl, 0.0, 0.0, 0.0, m_bowl, "robot", rgba),
        _resting_box("handle", handle, -r_bowl - handle[0] / 2.0 + 0.004, 0.0, m_handle, "human",
                     rgba),
    ]


def _build_wrench(handle: tuple[float, float, float], m_handle: float,
                  head: tuple[float, float, float], m_head: float, jaw_len: float,
                  jaw_width: float) -> list[Part]:
    """Open-end wrench: handle bar (human), head block and two jaws (robot).

    The head and jaws are 26-28 mm thick (real: ~8-10 mm) so a jaw can be grasped above the
    table; everything rests on the table.
    """
    hx, hy, hz = head
    x_head = handle[0] / 2.0 + hx / 2.0 - 0.002
    x_jaw = x_head + hx / 2.0 + jaw_len / 2.0 - 0.002
    y_jaw = hy / 2.0 - jaw_width / 2.0
    jaw = (jaw_len, jaw_width, hz)
    m_jaw = 0.25 * m_head
    return [
        _resting_box("handle", handle, 0.0, 0.0, m_handle, "human", _STEEL),
        _resting_box("head", head, x_head, 0.0, m_head - 2.0 * m_jaw, "robot", _STEEL),
        _resting_box("jaw_left", jaw, x_jaw, y_jaw, m_jaw, "robot", _STEEL),
        _resting_box("jaw_right", jaw, x_jaw, -y_jaw, m_jaw, "robot", _STEEL),
    ]


def _build_frying_pan(r: float, n_wall: int, wall_t: float, wall_h: float, base_t: float,
                      m_base: float, m_wall: float, handle: tuple[float, float, float],
                      m_handle: float, pan_rgba: RGBA, handle_rgba: RGBA) -> list[Part]:
    """Frying pan: base disc and a wall of ``n_wall`` boxes (robot; a wall segment is grasped
    across its thickness from above) and a handle (human) cantilevered at rim height."""
    parts = [_upright_cylinder("base", r - wall_t / 2.0, base_t, 0.0, 0.0, 0.0, m_base, "robot",
                               pan_rgba)]
    seg_len = 2.0 * r * math.sin(math.pi / n_wall) * 1.04  # slight overlap closes the corners
    r_mid = r - wall_t / 2.0
    for k in range(n_wall):
        # Offset by half a segment so no wall box sits where the handle joins (+x).
        ang = 2.0 * math.pi * (k + 0.5) / n_wall
        parts.append(_box(f"wall_{k:02d}", (wall_t, seg_len, wall_h),
                          (r_mid * math.cos(ang), r_mid * math.sin(ang), wall_h / 2.0),
                          m_wall / n_wall, "robot", pan_rgba, (0.0, 0.0, ang)))
    parts.append(_box("handle", handle, (r - 0.004 + handle[0] / 2.0, 0.0,
                                         wall_h - handle[2] / 2.0), m_handle, "human",
                      handle_rgba))
    return parts


def _build_toothbrush(handle: tuple[float, float, float], m_handle: float,
                      neck: tuple[float, float, float], m_neck: float,
                      head: tuple[float, float, float], m_head: float,
                      bristles: tuple[float, float, float], m_bristles: float,
                      rgba: RGBA) -> list[Part]:
    """Toothbrush lying on its back: handle (human), neck, head and a bristle block (robot).

    The head plate is 8 mm thick and the bristles 14 mm tall (real: ~5 mm and ~11 mm) so the
    bristle block, grasped across its width, sits at >= 12 mm.
    """
    x_neck = handle[0] / 2.0 + neck[0] / 2.0 - 0.002
    x_head = x_neck + neck[0] / 2.0 + head[0] / 2.0 - 0.002
    return [
        _resting_box("handle", handle, 0.0, 0.0, m_handle, "human", rgba),
        _resting_box("neck", neck, x_neck, 0.0, m_neck, "robot", rgba),
        _resting_box("head", head, x_head, 0.0, m_head, "robot", rgba),
        _box("bristles", bristles, (x_head, 0.0, head[2] + bristles[2] / 2.0 - 0.001),
             m_bristles, "robot", _WHITE_BRISTLE),
    ]


def _build_paintbrush(handle: tuple[float, float, float], m_handle: float,
                      ferrule: tuple[float, float, float], m_ferrule: float,
                      bristles: tuple[float, float, float], m_bristles: float) -> list[Part]:
    """Flat paintbrush lying flat: wooden handle (human), steel ferrule and bristles (robot).

    The ferrule is 26 mm thick (real: ~12-15 mm) so it can be grasped above the table.
    """
    x_ferrule = handle[0] / 2.0 + ferrule[0] / 2.0 - 0.004
    x_bristles = x_ferrule + ferrule[0] / 2.0 + bristles[0] / 2.0 - 0.002
    return [
        _resting_box("handle", handle, 0.0, 0.0, m_handle, "human", _WOOD),
        _resting_box("ferrule", ferrule, x_ferrule, 0.0, m_ferrule, "robot", _STEEL),
        _resting_box("bristles", bristles, x_bristles, 0.0, m_bristles, "robot", _TAN_BRISTLE),
    ]


def _build_ladle(r_bowl: float, h_bowl: float, m_bowl: float, handle_len: float,
                 handle_w: float, handle_t: float, m_handle: float,
                 handle_rgba: RGBA) -> list[Part]:
    """Ladle: bowl (robot, modelled solid, <= 65 mm across) resting on the table and a handle
    (human) sloping from the rim down to the table, where its tip rests."""
    start_x = r_bowl - 0.006
    start_z = h_bowl - handle_t / 2.0
    pitch = _sloping_bar_pitch(start_z, handle_len, handle_t)
    cx = start_x + 0.5 * handle_len * math.cos(pitch)
    cz = start_z - 0.5 * handle_len * math.sin(pitch)
    return [
        _upright_cylinder("bowl", r_bowl, h_bowl, 0.0, 0.0, 0.0, m_bowl, "robot", _STEEL),
        _box("handle", (handle_len, handle_w, handle_t), (cx, 0.0, cz), m_handle, "human",
             handle_rgba, (0.0, pitch, 0.0)),
    ]


def _build_scissors(pivot: tuple[float, float, float], m_pivot: float,
                    blades: tuple[float, float, float], m_blades: float,
                    loop: tuple[float, float], loop_bar: float, loop_t: float, m_loop: float,
                    loop_rgba: RGBA) -> list[Part]:
    """Closed scissors lying flat: two finger loops (human) on the table, a pivot block and
    the closed blades (robot).

    The blades (10 mm thick, real: ~4 mm) sit on the pivot block with their centre >= 12 mm
    above the table; the loops' weight keeps the centre of mass over the loops and pivot.
    """
    z_blades = pivot[2] - blades[2] / 2.0
    x_back = -pivot[0] / 2.0
    loop_x, loop_y = loop
    parts = [
        _resting_box("pivot", pivot, 0.0, 0.0, m_pivot, "robot", _DARK_STEEL),
        _box("blades", blades, (x_back + blades[0] / 2.0, 0.0, z_blades), m_blades, "robot",
             _STEEL),
    ]
    cx = x_back - loop_x / 2.0 + loop_bar
    gap = 0.002
    parts += _ring("loop_a", (cx, loop_y / 2.0 + gap / 2.0), loop_x, loop_y, loop_bar, loop_t,
                   m_loop, "human", loop_rgba)
    parts += _ring("loop_b", (cx, -loop_y / 2.0 - gap / 2.0), loop_x, loop_y, loop_bar, loop_t,
                   m_loop, "human", loop_rgba)
    return parts


def _build_flashlight(grip: tuple[float, float, float], m_grip: float, r_head: float,
                      l_head: float, m_head: float, rgba: RGBA) -> list[Part]:
    """Flashlight lying down: flat-sided grip box (human; flat so it cannot roll) and a round
    head (robot) whose lowest line also touches the table."""
    return [
        _resting_box("grip", grip, 0.0, 0.0, m_grip, "human", rgba),
        Part("head", "cylinder", (r_head, l_head), (grip[0] / 2.0 + l_head / 2.0 - 0.003, 0.0,
             r_head), (0.0, math.pi / 2.0, 0.0), m_head, "robot", rgba),
    ]


def _build_bottle(r_body: float, h_body: float, m_body: float, r_shoulder: float,
                  h_shoulder: float, m_shoulder: float, r_neck: float, h_neck: float,
                  m_neck: float, r_cap: float, h_cap: float, m_cap: float, body_rgba: RGBA,
                  cap_rgba: RGBA) -> list[Part]:
    """Bottle standing upright: body (human), shoulder, neck and cap (robot)."""
    z = 0.0
    parts = [_upright_cylinder("body", r_body, h_body, 0.0, 0.0, z, m_body, "human", body_rgba)]
    z += h_body
    parts.append(_upright_cylinder("shoulder", r_shoulder, h_shoulder, 0.0, 0.0, z - 0.001,
                                   m_shoulder, "robot", body_rgba))
    z += h_shoulder - 0.001
    parts.append(_upright_cylinder("neck", r_neck, h_neck, 0.0, 0.0, z - 0.001, m_neck, "robot",
                                   body_rgba))
    z += h_neck - 0.001
    parts.append(_upright_cylinder("cap", r_cap, h_cap, 0.0, 0.0, z - 0.001, m_cap, "robot",
                                   cap_rgba))
    return parts


def _build_kettle(r: float, h: float, m_body: float, spout_len: float, spout_pitch: float,
                  m_spout: float, reach: float, m_handle: float, body_rgba: RGBA,
                  handle_rgba: RGBA) -> list[Part]:
    """Kettle: body, lid, bar-shaped lid knob and spout (robot; the knob and spout are
    graspable) and a side loop handle (human)."""
    r_lid = 0.6 * r
    lid_t = 0.008
    knob = (0.036, 0.014, 0.022)
    spout_t = 0.02
    # Spout rises towards -x; a symmetric box pitched by +p about y has that axis.
    cx = -r - 0.5 * spout_len * math.cos(spout_pitch) + 0.008
    cz = 0.35 * h + 0.5 * spout_len * math.sin(spout_pitch)
    parts = [
        _upright_cylinder("body", r, h, 0.0, 0.0, 0.0, m_body, "robot", body_rgba),
        _upright_cylinder("lid", r_lid, lid_t, 0.0, 0.0, h - 0.001, 0.03, "robot", body_rgba),
        _box("lid_knob", knob, (0.0, 0.0, h + lid_t - 0.002 + knob[2] / 2.0), 0.012, "robot",
             handle_rgba),
        _box("spout", (spout_len, spout_t, spout_t), (cx, 0.0, cz), m_spout, "robot", body_rgba,
             (0.0, spout_pitch, 0.0)),
    ]
    parts += _side_handle("handle", r, 0.25 * h, 0.9 * h, reach, 0.016, 0.022, m_handle,
                          handle_rgba)
    return parts


# Per category: (builder, what a person holds, one parameter set per instance). Instances
# differ in proportions (lengths, radii, mass split), not by a uniform scale.
_Builder = Callable[..., list[Part]]
_LIBRARY: dict[str, tuple[_Builder, str, tuple[dict[str, object], ...]]] = {
    "mug": (_build_mug, "handle", (
        dict(r=0.030, h=0.095, m_body=0.30, reach=0.024, m_handle=0.04, body_rgba=_WHITE_CERAMIC),
        dict(r=0.031, h=0.075, m_body=0.24, reach=0.020, m_handle=0.03, body_rgba=_BLUE_CERAMIC),
        dict(r=0.028, h=0.120, m_body=0.33, reach=0.028, m_handle=0.05,
             body_rgba=_WHITE_CERAMIC),
    )),
    "knife": (_build_knife, "handle", (
        dict(handle=(0.090, 0.020, 0.022), m_handle=0.035, blade=(0.085, 0.008, 0.026),
             m_blade=0.025, handle_rgba=_BLACK_PLASTIC),
        dict(handle=(0.120, 0.025, 0.028), m_handle=0.090, blade=(0.190, 0.008, 0.045),
             m_blade=0.120, handle_rgba=_DARK_WOOD),
    )),
    "screwdriver": (_build_screwdriver, "handle", (
        dict(handle=(0.090, 0.028, 0.028), m_handle=0.060, r_shaft=0.003, l_shaft=0.100,
             m_shaft=0.025, handle_rgba=_RED_PLASTIC),
        dict(handle=(0.055, 0.032, 0.032), m_handle=0.050, r_shaft=0.0035, l_shaft=0.035,
             m_shaft=0.012, handle_rgba=_YELLOW_PLASTIC),
        dict(handle=(0.110, 0.032, 0.032), m_handle=0.130, r_shaft=0.0035, l_shaft=0.180,
             m_shaft=0.054, handle_rgba=_BLACK_PLASTIC),
    )),
    "hammer": (_build_hammer, "handle", (
        dict(head=(0.030, 0.110, 0.030), m_head=0.35, handle=(0.240, 0.028, 0.020),
             m_handle=0.12, handle_rgba=_WOOD),
        dict(head=(0.026, 0.085, 0.026), m_head=0.22, handle=(0.200, 0.024, 0.018),
             m_handle=0.08, handle_rgba=_BLACK_PLASTIC),
    )),
    "spatula": (_build_spatula, "handle", (
        dict(handle=(0.160, 0.022, 0.026), m_handle=0.060, head=(0.085, 0.060, 0.010),
             m_head=0.035, rgba=_BLACK_PLASTIC),
        dict(handle=(0.140, 0.020, 0.028), m_handle=0.050, head=(0.110, 0.055, 0.009),
             m_head=0.040, rgba=_SILICONE_RED),
    )),
    "spoon": (_build_spoon, "handle", (
        dict(r_bowl=0.020, h_bowl=0.026, m_bowl=0.027, handle=(0.130, 0.014, 0.008),
             m_handle=0.025, rgba=_STEEL),
        dict(r_bowl=0.026, h_bowl=0.028, m_bowl=0.030, handle=(0.250, 0.016, 0.014),
             m_handle=0.050, rgba=_WOOD),
    )),
    "wrench": (_build_wrench, "handle", (
        dict(handle=(0.140, 0.018, 0.010), m_handle=0.08, head=(0.016, 0.042, 0.026),
             m_head=0.06, jaw_len=0.026, jaw_width=0.012),
        dict(handle=(0.200, 0.024, 0.012), m_handle=0.16, head=(0.020, 0.056, 0.028),
             m_head=0.10, jaw_len=0.032, jaw_width=0.015),
    )),
    "frying_pan": (_build_frying_pan, "handle", (
        dict(r=0.100, n_wall=12, wall_t=0.006, wall_h=0.035, base_t=0.004, m_base=0.30,
             m_wall=0.15, handle=(0.150, 0.025, 0.018), m_handle=0.10, pan_rgba=_CAST_IRON,
             handle_rgba=_BLACK_PLASTIC),
        dict(r=0.120, n_wall=14, wall_t=0.007, wall_h=0.030, base_t=0.005, m_base=0.34,
             m_wall=0.16, handle=(0.185, 0.022, 0.020), m_handle=0.12, pan_rgba=_DARK_STEEL,
             handle_rgba=_WOOD),
    )),
    "toothbrush": (_build_toothbrush, "handle", (
        dict(handle=(0.115, 0.016, 0.012), m_handle=0.032, neck=(0.040, 0.008, 0.007),
             m_neck=0.005, head=(0.030, 0.013, 0.008), m_head=0.008,
             bristles=(0.028, 0.012, 0.014), m_bristles=0.007, rgba=_BLUE_PLASTIC),
        dict(handle=(0.140, 0.028, 0.028), m_handle=0.100, neck=(0.050, 0.010, 0.010),
             m_neck=0.008, head=(0.026, 0.016, 0.010), m_head=0.006,
             bristles=(0.025, 0.016, 0.014), m_bristles=0.006, rgba=_GREEN_PLASTIC),
    )),
    "paintbrush": (_build_paintbrush, "handle", (
        dict(handle=(0.150, 0.014, 0.014), m_handle=0.025, ferrule=(0.028, 0.028, 0.026),
             m_ferrule=0.020, bristles=(0.045, 0.026, 0.022), m_bristles=0.015),
        dict(handle=(0.120, 0.024, 0.018), m_handle=0.050, ferrule=(0.030, 0.055, 0.026),
             m_ferrule=0.040, bristles=(0.060, 0.053, 0.024), m_bristles=0.040),
    )),
    "ladle": (_build_ladle, "handle", (
        dict(r_bowl=0.030, h_bowl=0.035, m_bowl=0.10, handle_len=0.22, handle_w=0.016,
             handle_t=0.008, m_handle=0.06, handle_rgba=_STEEL),
        dict(r_bowl=0.031, h_bowl=0.048, m_bowl=0.12, handle_len=0.27, handle_w=0.022,
             handle_t=0.012, m_handle=0.05, handle_rgba=_BLACK_PLASTIC),
    )),
    "scissors": (_build_scissors, "finger loops", (
        dict(pivot=(0.028, 0.020, 0.020), m_pivot=0.012, blades=(0.090, 0.016, 0.010),
             m_blades=0.035, loop=(0.035, 0.026), loop_bar=0.006, loop_t=0.008, m_loop=0.025,
             loop_rgba=_ORANGE_PLASTIC),
        dict(pivot=(0.030, 0.024, 0.022), m_pivot=0.015, blades=(0.125, 0.020, 0.010),
             m_blades=0.060, loop=(0.048, 0.030), loop_bar=0.007, loop_t=0.009, m_loop=0.045,
             loop_rgba=_BLACK_PLASTIC),
    )),
    "flashlight": (_build_flashlight, "grip", (
        dict(grip=(0.120, 0.028, 0.030), m_grip=0.10, r_head=0.020, l_head=0.040, m_head=0.06,
             rgba=_BLACK_PLASTIC),
        dict(grip=(0.100, 0.020, 0.022), m_grip=0.04, r_head=0.013, l_head=0.030, m_head=0.02,
             rgba=_DARK_STEEL),
        dict(grip=(0.160, 0.036, 0.040), m_grip=0.20, r_head=0.030, l_head=0.060, m_head=0.15,
             rgba=_YELLOW_PLASTIC),
    )),
    "bottle": (_build_bottle, "body", (
        dict(r_body=0.033, h_body=0.150, m_body=0.45, r_shoulder=0.025, h_shoulder=0.020,
             m_shoulder=0.02, r_neck=0.013, h_neck=0.030, m_neck=0.01, r_cap=0.015,
             h_cap=0.018, m_cap=0.005, body_rgba=_CLEAR_PET, cap_rgba=_BLUE_PLASTIC),
        dict(r_body=0.036, h_body=0.180, m_body=0.50, r_shoulder=0.026, h_shoulder=0.030,
             m_shoulder=0.05, r_neck=0.014, h_neck=0.070, m_neck=0.06, r_cap=0.0145,
             h_cap=0.020, m_cap=0.005, body_rgba=_GREEN_GLASS, cap_rgba=_CORK),
    )),
    "kettle": (_build_kettle, "handle", (
        dict(r=0.070, h=0.150, m_body=0.42, spout_len=0.070, spout_pitch=math.radians(45.0),
             m_spout=0.04, reach=0.035, m_handle=0.08, body_rgba=_STEEL,
             handle_rgba=_BLACK_PLASTIC),
        dict(r=0.080, h=0.120, m_body=0.45, spout_len=0.055, spout_pitch=math.radians(35.0),
             m_spout=0.04, reach=0.030, m_handle=0.10, body_rgba=_WHITE_CERAMIC,
             handle_rgba=_DARK_WOOD),
    )),
}

CATEGORIES: tuple[str, ...] = tuple(_LIBRARY)
HUMAN_PART_OF: dict[str, str] = {name: entry[1] for name, entry in _LIBRARY.items()}


def _canonical(category: str) -> str:
    """Normalise ``"Frying pan"`` / ``"frying-pan"`` to ``"frying_pan"``; raise if unknown."""
    if not isinstance(category, str):
        raise UnknownObjectError(
            f"object category must be a string, got {category!r}; known: {', '.join(CATEGORIES)}"
        )
    key = category.strip().lower().replace("-", "_").replace(" ", "_")
    if key not in _LIBRARY:
        raise UnknownObjectError(
            f"unknown object category {category!r}; known: {', '.join(CATEGORIES)}"
        )
    return key


def instances_of(category: str) -> int:
    """Number of instances defined for ``category``; raises UnknownObjectError."""
    return len(_LIBRARY[_canonical(category)][2])


def make_object(category: str, instance: int = 0) -> ObjectModel:
    """Build one instance of a category.

    Parameters
    ----------
    category
        One of :data:`CATEGORIES` (case, spaces and hyphens are normalised).
    instance
        0 .. ``instances_of(category) - 1``.

    Returns
    -------
    ObjectModel
        Parts in the object frame: z = 0 on the table, origin below the centre of mass.

    Raises
    ------
    UnknownObjectError
        For an unknown category (the message lists the known ones).
    ValueError
        For a negative, too large or non-integer instance (the message says how many exist).
    """
    key = _canonical(category)
    builder, _, variants = _LIBRARY[key]
    n = len(variants)
    if isinstance(instance, bool) or not isinstance(instance, (int, np.integer)):
        raise ValueError(f"instance must be an integer in 0..{n - 1} for {key!r}, got "
                         f"{instance!r}")
    if not 0 <= instance < n:
        raise ValueError(f"{key!r} has {n} instances (0..{n - 1}); got instance {instance}")
    parts = builder(**variants[int(instance)])
    # Recentre so the object frame origin is directly below the centre of mass.
    masses = np.array([part.mass for part in parts])
    com_xy = (masses[:, None] * np.array([part.xyz[:2] for part in parts])).sum(0) / masses.sum()
    shifted = tuple(
        Part(part.name, part.shape, part.size,
             (float(part.xyz[0] - com_xy[0]), float(part.xyz[1] - com_xy[1]), part.xyz[2]),
             part.rpy, part.mass, part.label, part.rgba)
        for part in parts
    )
    return ObjectModel(key, int(instance), shifted)


# --------------------------------------------------------------------------------------------
# URDF
# --------------------------------------------------------------------------------------------


def _fmt(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _geometry_xml(part: Part) -> str:
    if part.shape == "box":
        return f'<box size="{_fmt(part.size)}"/>'
    if part.shape == "cylinder":
        return f'<cylinder radius="{part.size[0]:.9g}" length="{part.size[1]:.9g}"/>'
    return f'<sphere radius="{part.size[0]:.9g}"/>'


def _link_xml(part: Part, xyz: tuple[float, ...], rpy: tuple[float, ...]) -> str:
    ixx, iyy, izz = part.inertia_diagonal
    origin = f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
    geometry = _geometry_xml(part)
    return (
        f"  <link name={quoteattr(part.name)}>\n"
        f"    <inertial>\n      {origin}\n      <mass value=\"{part.mass:.9g}\"/>\n"
        f'      <inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" '
        f'izz="{izz:.9g}"/>\n    </inertial>\n'
        f"    <visual>\n      {origin}\n      <geometry>{geometry}</geometry>\n"
        f"      <material name={quoteattr(part.name + '_material')}>"
        f'<color rgba="{_fmt(part.rgba)}"/></material>\n    </visual>\n'
        f"    <collision>\n      {origin}\n      <geometry>{geometry}</geometry>\n"
        f"    </collision>\n  </link>\n"
    )


def object_urdf(model: ObjectModel) -> str:
    """URDF text for ``model``.

    The first part is the base link, whose link frame is the object frame (the part's pose is
    the offset of its inertial, visual and collision origins); every other part is a link
    whose frame is the part's centre, attached to the base by a fixed joint at the part's pose.
    """
    base = model.parts[0]
    chunks = ['<?xml version="1.0"?>\n', f"<robot name={quoteattr(model.name)}>\n",
              _link_xml(base, base.xyz, base.rpy)]
    for part in model.parts[1:]:
        chunks.append(_link_xml(part, _ZERO, _ZERO))
        chunks.append(
            f"  <joint name={quoteattr(base.name + '_to_' + part.name)} type=\"fixed\">\n"
            f"    <parent link={quoteattr(base.name)}/>\n"
            f"    <child link={quoteattr(part.name)}/>\n"
            f'    <origin xyz="{_fmt(part.xyz)}" rpy="{_fmt(part.rpy)}"/>\n'
            f"  </joint>\n"
        )
    chunks.append("</robot>\n")
    return "".join(chunks)


# --------------------------------------------------------------------------------------------
# Spawning in pybullet
# --------------------------------------------------------------------------------------------


@dataclass
class SpawnedObject:
    """An object loaded into a pybullet client.

    Attributes
    ----------
    body_id
        pybullet body unique id.
    model
        The object's model.
    link_labels
        pybullet link index (-1 = base) -> ``"human"`` / ``"robot"``.
    """

    body_id: int
    model: ObjectModel | None
    link_labels: Mapping[int, str] = field(default_factory=dict)
    name: str = ""
    human_box: HumanBox | None = None
    """The part a person holds as a box in the base link frame (objects of an external set
    whose handle is no link of its own); None when the links' labels say it."""
    settle_time: float | None = None
    """External objects: simulated time (s) from the drop until it came to rest."""
    settled_tilt: float | None = None
    """External objects: how far (rad) its vertical axis turned from ``resting_rpy`` while
    it came to rest."""

    def __post_init__(self) -> None:
        if not self.name and self.model is not None:
            self.name = self.model.name


def _link_names(client: int, body_id: int) -> dict[int, str]:
    """pybullet link index (-1 = base) -> URDF link name (matched by name, not file order)."""
    names = {-1: p.getBodyInfo(body_id, physicsClientId=client)[0].decode()}
    for j in range(p.getNumJoints(body_id, physicsClientId=client)):
        names[j] = p.getJointInfo(body_id, j, physicsClientId=client)[12].decode()
    return names


def _set_friction(client: int, body_id: int) -> None:
    """The library's friction on every link (the URDF <contact> tags are not applied
    reliably)."""
    for link in _link_ids(client, body_id):
        p.changeDynamics(body_id, link, lateralFriction=LATERAL_FRICTION,
                         spinningFriction=SPINNING_FRICTION, rollingFriction=ROLLING_FRICTION,
                         frictionAnchor=1, physicsClientId=client)


def _step_for(client: int, seconds: float) -> None:
    """Step the client's simulation for ``seconds`` at its own time step."""
    dt = float(p.getPhysicsEngineParameters(physicsClientId=client)["fixedTimeStep"])
    for _ in range(int(math.ceil(seconds / dt - 1e-9))):
        p.stepSimulation(physicsClientId=client)


def _link_ids(client: int, body_id: int) -> list[int]:
    return [-1, *range(p.getNumJoints(body_id, physicsClientId=client))]


def _max_link_speed(client: int, body_id: int) -> float:
    speeds = [float(np.linalg.norm(p.getBaseVelocity(body_id, physicsClientId=client)[0]))]
    n = p.getNumJoints(body_id, physicsClientId=client)
    if n:
        states = p.getLinkStates(body_id, list(range(n)), computeLinkVelocity=1,
                                 computeForwardKinematics=1, physicsClientId=client)
        speeds += [float(np.linalg.norm(state[6])) for state in states]
    return max(speeds)


def _object_frame_tilt(client: int, body_id: int, base: Part) -> float:
    """Angle (rad) between the object frame's z axis and world z.

    pybullet reports the base's inertial frame, which is the object frame rotated by the
    base part's rpy; undo that rotation first.
    """
    _, q_com = p.getBasePositionAndOrientation(body_id, physicsClientId=client)
    r_com = np.array(p.getMatrixFromQuaternion(q_com)).reshape(3, 3)
    r_inertial = np.array(
        p.getMatrixFromQuaternion(p.getQuaternionFromEuler(base.rpy))).reshape(3, 3)
    r_object = r_com @ r_inertial.T
    return float(math.acos(float(np.clip(r_object[2, 2], -1.0, 1.0))))


def spawn_object(client: int, model: ObjectModel, position_xy: tuple[float, float], yaw: float,
                 support_z: float, urdf_dir: Path, settle_s: float = 1.0) -> SpawnedObject:
    """Load ``model`` resting on a horizontal support and let it settle.

    The URDF is written to a unique file under ``urdf_dir`` (pybullet caches URDFs by path),
    loaded with ``URDF_USE_INERTIA_FROM_FILE`` and a free base, its object frame placed at
    ``(x, y, support_z + 2 mm)`` with the given yaw, friction applied to every link
    (lateral 1.0, spinning 0.005, rolling 0, friction anchor on), and the simulation is
    stepped with the client's own time step for ``settle_s``. The client must already have
    gravity and the support; every other body in it is stepped too.

    Parameters
    ----------
    client
        pybullet physics client id.
    model
        Object to load.
    position_xy
        World (x, y) of the object frame origin, m.
    yaw
        Rotation about world z, rad.
    support_z
        Height of the supporting surface, m.
    urdf_dir
        Folder for the generated URDF (created if missing).
    settle_s
        Simulated settling time, s.

    Returns
    -------
    SpawnedObject

    Raises
    ------
    RuntimeError
        If after settling the object still moves (> 1 cm/s), has fallen below the support,
        has tilted more than 5 degrees from its designed resting pose or slid more than 2 cm.
        The body is removed from the simulation before raising.
    """
    if settle_s < 0.0:
        raise ValueError(f"settle_s must be >= 0, got {settle_s}")
    urdf_dir = Path(urdf_dir)
    urdf_dir.mkdir(parents=True, exist_ok=True)
    path = urdf_dir / f"{model.name}_{uuid.uuid4().hex}.urdf"
    path.write_text(object_urdf(model))

    start = (float(position_xy[0]), float(position_xy[1]), float(support_z) + SPAWN_CLEARANCE)
    # Implicit cylinders: the default convex-hull cylinders sink ~1 mm and tilt the object.
    flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER
    body_id = p.loadURDF(str(path), basePosition=start,
                         baseOrientation=p.getQuaternionFromEuler((0.0, 0.0, float(yaw))),
                         useFixedBase=False, flags=flags, physicsClientId=client)
    link_labels = {link: model.part(name).label
                   for link, name in _link_names(client, body_id).items()}
    _set_friction(client, body_id)
    spawned = SpawnedObject(body_id, model, link_labels)

    com0 = np.array(p.getBasePositionAndOrientation(body_id, physicsClientId=client)[0])
    _step_for(client, settle_s)

    speed = _max_link_speed(client, body_id)
    tilt = _object_frame_tilt(client, body_id, model.parts[0])
    com = np.array(p.getBasePositionAndOrientation(body_id, physicsClientId=client)[0])
    lowest = min(p.getAABB(body_id, link, physicsClientId=client)[0][2]
                 for link in _link_ids(client, body_id))
    slide = float(np.linalg.norm(com[:2] - com0[:2]))
    _check_settled(client, body_id, model.name, lowest - support_z, tilt, slide, speed,
                   settle_s, "its resting pose")
    return spawned


def _check_settled(client: int, body_id: int, name: str, drop: float, tilt: float,
                   slide: float, speed: float, settle_s: float, rest: str) -> None:
    """Remove the body and raise RuntimeError if it fell (``drop``: lowest point above the
    support, m), tipped (rad), slid (m) or still moves (m/s) after settling."""
    problem = None
    if drop < -FALL_TOLERANCE:
        problem = f"fell off the support (lowest point {drop:+.3f} m)"
    elif tilt > TIP_TOLERANCE:
        problem = f"tipped {math.degrees(tilt):.1f} deg from {rest}"
    elif slide > SLIDE_TOLERANCE:
        problem = f"slid {slide * 1000.0:.0f} mm while settling"
    elif speed > SETTLED_SPEED:
        problem = f"still moving at {speed:.3f} m/s after {settle_s} s"
    if problem is not None:
        p.removeBody(body_id, physicsClientId=client)
        raise RuntimeError(f"{name} did not settle: {problem}")


def _absolute_mesh_urdf(urdf: Path, folder: Path) -> Path:
    """A copy of ``urdf`` in ``folder`` with every file it names made absolute: pybullet looks
    for a relative mesh in the process's working directory before the URDF's own folder, so a
    relative name could load a file from outside the object set."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(urdf)
    for element in tree.getroot().iter():
        name = element.get("filename")
        if name is not None and not Path(name).is_absolute():
            element.set("filename", str((urdf.parent / name).resolve()))
    out = folder / urdf.name
    tree.write(out)
    return out


def _supports(client: int, support_z: float, skip: int) -> list[tuple[float, ...]]:
    """(x_min, x_max, y_min, y_max) of each fixed, single-link body whose top is at
    ``support_z``: the table(s) an object rests on."""
    rects: list[tuple[float, ...]] = []
    for k in range(p.getNumBodies(physicsClientId=client)):
        body = p.getBodyUniqueId(k, physicsClientId=client)
        if body == skip or p.getNumJoints(body, physicsClientId=client) != 0:
            continue
        if p.getDynamicsInfo(body, -1, physicsClientId=client)[0] != 0.0:
            continue
        lo, hi = p.getAABB(body, -1, physicsClientId=client)
        if abs(hi[2] - support_z) <= SUPPORT_MATCH:
            rects.append((float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])))
    return rects


def _rested(window: deque[tuple[np.ndarray, tuple[float, ...], float]], dt: float) -> bool:
    """Whether the body rested over ``window`` (per step: link centres, base quaternion, and
    its motion: the larger of speed / REST_SPEED and spin / REST_SPIN).

    At rest: on average slower than the rest speeds from the first entry to the last, slow
    (motion < 1) at three steps in four, and slow and not speeding up at the end (the median
    motion of the last quarter at most 0.5, and at most the whole window's + 0.1; the first
    quarter may still hold the landing). A contact's solver jitter kicks the
    velocity of a body that does not move for one step in several: it does not count. A tool
    balanced where it was dropped starts to tip over slowly and ever faster: that does.
    """
    span = (len(window) - 1) * dt
    coms0, q0, _ = window[0]
    coms1, q1, _ = window[-1]
    moved = float(np.max(np.linalg.norm(coms1 - coms0, axis=1)))
    turned = 2.0 * math.acos(min(1.0, abs(float(np.dot(q0, q1)))))
    motion = np.array([m for _, _, m in list(window)[1:]])
    quarter = max(1, len(motion) // 4)
    return bool(moved < REST_SPEED * span and turned < REST_SPIN * span
                and np.mean(motion < 1.0) >= REST_SLOW_SHARE
                and np.median(motion[-quarter:]) <= min(0.5, np.median(motion) + 0.1))


def settle_until_rest(client: int, body_id: int, name: str, support_z: float,
                      max_settle_s: float = REST_BOUND) -> tuple[float, float]:
    """Step the client until ``body_id`` comes to rest; it stays in the pose it rests in.

    At rest: every link slower than 5 mm/s and the body turning slower than 0.05 rad/s for
    0.25 s: on average over that time (each link's displacement, the base's rotation), at
    three steps in four (a contact's one-step solver jitter, which kicks the velocity of a
    body that does not move, passes) and not speeding up (a tool balanced where it was
    dropped, slowly starting to tip over, has not come to rest). Once it rests it is nudged
    (0.05 rad/s about a horizontal axis) and stepped until it rests again, so a tool the
    symmetric drop left balanced (an unstable rest pybullet can hold for a second) tips over
    now rather than during the session. The table is every fixed
    single-link body whose top is within 5 mm of ``support_z``; with none found only the fall
    below it is checked.

    Returns
    -------
    (settle_time, tilt)
        When it came to rest (the last step it moved faster than the rest speeds, s after
        the drop; before the nudge when the nudge left it where it was) and how far its
        vertical axis turned meanwhile (rad).

    Raises
    ------
    RuntimeError
        One line naming the object, after removing it from the simulation, when it does not
        come to rest within ``max_settle_s``, leaves the table (its centre of mass more than
        1 cm below the table top, or beyond the table's edges) or explodes
        (a link faster than 5 m/s, or a pose or velocity that is not finite).
    """
    if not max_settle_s > 0.0:
        raise ValueError(f"max_settle_s must be > 0, got {max_settle_s}")
    dt = float(p.getPhysicsEngineParameters(physicsClientId=client)["fixedTimeStep"])
    links = _link_ids(client, body_id)
    masses = np.array([p.getDynamicsInfo(body_id, li, physicsClientId=client)[0]
                       for li in links])
    supports = _supports(client, support_z, body_id)
    _, orn0 = p.getBasePositionAndOrientation(body_id, physicsClientId=client)
    r0 = np.array(p.getMatrixFromQuaternion(orn0)).reshape(3, 3)

    def refuse(problem: str) -> None:
        p.removeBody(body_id, physicsClientId=client)
        raise RuntimeError(f"{name} {problem}")

    hold = max(1, int(math.ceil(REST_HOLD / dt - 1e-9)))
    window: deque[tuple[np.ndarray, tuple[float, ...], float]] = deque(maxlen=hold + 1)
    speed = spin = last_moving = 0.0
    first_rest: tuple[float, np.ndarray] | None = None
    for step in range(1, int(math.ceil(max_settle_s / dt - 1e-9)) + 1):
        p.stepSimulation(physicsClientId=client)
        t = step * dt
        pos, orn = p.getBasePositionAndOrientation(body_id, physicsClientId=client)
        lin, ang = p.getBaseVelocity(body_id, physicsClientId=client)
        coms, speeds = [np.asarray(pos, dtype=float)], [float(np.linalg.norm(lin))]
        if len(links) > 1:
            for state in p.getLinkStates(body_id, links[1:], computeLinkVelocity=1,
                                         computeForwardKinematics=1, physicsClientId=client):
                coms.append(np.asarray(state[0], dtype=float))
                speeds.append(float(np.linalg.norm(state[6])))
        spin = float(np.linalg.norm(ang))
        speed = max(speeds)
        if not (np.all(np.isfinite(coms)) and np.all(np.isfinite(orn)) and math.isfinite(speed)
                and math.isfinite(spin)):
            refuse(f"explodes: its pose or velocity is not finite after {t:.2f} s")
        if speed > EXPLODE_SPEED:
            refuse(f"explodes: a link moved at {speed:.1f} m/s (over {EXPLODE_SPEED:g} m/s) "
                   f"after {t:.2f} s")
        # the centre of mass, not the AABB: a compound (convex-decomposed) link's AABB is its
        # local box turned, which dips below the table when a tilted tool rests on it
        com = (masses[:, None] * np.asarray(coms)).sum(axis=0) / masses.sum()
        if com[2] < support_z - FALL_TOLERANCE:
            refuse(f"left the table: its centre of mass fell {(support_z - com[2]) * 1000:.0f} "
                   f"mm below the table top after {t:.2f} s")
        if supports and not any(x0 <= com[0] <= x1 and y0 <= com[1] <= y1
                                for x0, x1, y0, y1 in supports):
            refuse(f"left the table: its centre of mass went over the edge at "
                   f"({com[0]:.3f}, {com[1]:.3f}) m after {t:.2f} s")
        motion = max(speed / REST_SPEED, spin / REST_SPIN)
        last_moving = last_moving if motion < 1.0 else t
        window.append((np.asarray(coms), tuple(orn), motion))
        if len(window) > hold and _rested(window, dt):
            r1 = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
            if first_rest is None:
                # nudge it and let it rest again: a tool balanced where it was dropped (an
                # unstable rest the symmetric drop can hold for a second) tips over now,
                # not later in the session
                first_rest = (last_moving, r1)
                lin_now, ang_now = p.getBaseVelocity(body_id, physicsClientId=client)
                p.resetBaseVelocity(body_id, lin_now,
                                    np.asarray(ang_now) + REST_SPIN * _NUDGE_AXIS,
                                    physicsClientId=client)
                window.clear()
                continue
            tilt = math.acos(float(np.clip((r1 @ r0.T)[2, 2], -1.0, 1.0)))
            back = math.acos(float(np.clip((np.trace(r1 @ first_rest[1].T) - 1.0) / 2.0,
                                           -1.0, 1.0)))
            # back where the nudge found it: it had come to rest then
            return (first_rest[0] if back < NUDGE_SAME else last_moving), tilt
    refuse(f"did not come to rest within {max_settle_s:g} s (still moving at "
           f"{speed * 1000:.0f} mm/s, turning at {spin:.2f} rad/s)")
    raise AssertionError("unreachable")  # refuse raised


def spawn_external(client: int, obj: ExternalObject, position_xy: tuple[float, float],
                   yaw: float, support_z: float,
                   max_settle_s: float = REST_BOUND) -> SpawnedObject:
    """Load an object of an external set onto a horizontal support and let it come to rest.

    The base link is turned to the object's ``resting_rpy`` and then by ``yaw`` about world z,
    placed at (x, y) with its lowest point 2 mm above ``support_z``, given the library's
    friction, and stepped until it rests (`settle_until_rest`, at most ``max_settle_s``): a
    tool whose natural rest is tilted, or whose heavy head creeps for a while, is kept in the
    pose it comes to rest in. ``settle_time`` and ``settled_tilt`` say how it went.

    Raises
    ------
    RuntimeError
        When pybullet cannot load the URDF, or the object never comes to rest within the
        bound, leaves the table or explodes (it is removed first; one line naming it).
    """
    q_rest = p.getQuaternionFromEuler(obj.resting_rpy)
    q_yaw = p.getQuaternionFromEuler((0.0, 0.0, float(yaw)))
    _, orientation = p.multiplyTransforms((0, 0, 0), q_yaw, (0, 0, 0), q_rest)
    try:
        with tempfile.TemporaryDirectory(prefix="handover-urdf-") as tmp:
            body_id = p.loadURDF(str(_absolute_mesh_urdf(Path(obj.urdf), Path(tmp))),
                                 basePosition=(0.0, 0.0, 0.0),
                                 baseOrientation=orientation, useFixedBase=False,
                                 flags=p.URDF_USE_INERTIA_FROM_FILE
                                 | p.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=client)
    except p.error as exc:
        raise RuntimeError(f"{obj.name}: pybullet could not load {obj.urdf} ({exc})") from None
    links = _link_ids(client, body_id)
    lowest = min(p.getAABB(body_id, li, physicsClientId=client)[0][2] for li in links)
    pos, orn = p.getBasePositionAndOrientation(body_id, physicsClientId=client)
    start = (float(position_xy[0]) + pos[0], float(position_xy[1]) + pos[1],
             pos[2] - lowest + float(support_z) + SPAWN_CLEARANCE)
    p.resetBasePositionAndOrientation(body_id, start, orn, physicsClientId=client)
    labels = {li: ("human" if name in obj.human_links else "robot")
              for li, name in _link_names(client, body_id).items()}
    _set_friction(client, body_id)
    settle_time, tilt = settle_until_rest(client, body_id, obj.name, float(support_z),
                                          max_settle_s)
    return SpawnedObject(body_id, None, labels, name=obj.name, human_box=obj.human_box,
                         settle_time=settle_time, settled_tilt=tilt)


def base_link_pose(client: int, spawned: SpawnedObject) -> np.ndarray:
    """T_world_base: the (4, 4) pose of the object's URDF base link frame, m.

    pybullet reports the base's inertial frame; the link frame is that less the inertial
    offset the URDF gives.
    """
    pos, orn = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=client)
    info = p.getDynamicsInfo(spawned.body_id, -1, physicsClientId=client)
    inv_pos, inv_orn = p.invertTransform(info[3], info[4])
    link_pos, link_orn = p.multiplyTransforms(pos, orn, inv_pos, inv_orn)
    T = np.eye(4)
    T[:3, :3] = np.asarray(p.getMatrixFromQuaternion(link_orn)).reshape(3, 3)
    T[:3, 3] = link_pos
    return T


def human_link_indices(spawned: SpawnedObject) -> tuple[int, ...]:
    """pybullet link indices (-1 = base) of the human-labelled parts, sorted."""
    return tuple(sorted(k for k, label in spawned.link_labels.items() if label == "human"))


def robot_link_indices(spawned: SpawnedObject) -> tuple[int, ...]:
    """pybullet link indices (-1 = base) of the robot-labelled parts, sorted."""
    return tuple(sorted(k for k, label in spawned.link_labels.items() if label == "robot"))


def human_region_centroid(client: int, spawned: SpawnedObject) -> np.ndarray:
    """World-frame centre (m, shape (3,)) of the part a person holds: the mass-weighted centre
    of the human-labelled links, or the centre of the human box."""
    if spawned.human_box is not None:
        T = base_link_pose(client, spawned)
        return T[:3, :3] @ np.asarray(spawned.human_box.center) + T[:3, 3]
    total = 0.0
    acc = np.zeros(3)
    for link in human_link_indices(spawned):
        mass = float(p.getDynamicsInfo(spawned.body_id, link, physicsClientId=client)[0])
        if link == -1:
            pos = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=client)[0]
        else:
            pos = p.getLinkState(spawned.body_id, link, computeForwardKinematics=True,
                                 physicsClientId=client)[0]
        acc += mass * np.asarray(pos, dtype=float)
        total += mass
    if total <= 0.0:
        raise ValueError(f"{spawned.name} has no human-labelled links")
    return acc / total
