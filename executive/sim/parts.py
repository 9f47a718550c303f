"""The part model of the object library: labelled primitive parts and their URDF.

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal
from xml.sax.saxutils import quoteattr

__all__ = [
    "Label",
    "ObjectModel",
    "Part",
    "RGBA",
    "Shape",
    "box",
    "object_urdf",
    "resting_box",
    "ring",
    "side_handle",
    "sloping_bar_pitch",
    "upright_cylinder",
]

Shape = Literal["box", "cylinder", "sphere"]
Label = Literal["human", "robot"]
RGBA = tuple[float, float, float, float]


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


def box(name: str, size: tuple[float, float, float], xyz: tuple[float, float, float],
        mass: float, label: Label, rgba: RGBA,
        rpy: tuple[float, float, float] = _ZERO) -> Part:
    """Box part with full extents ``size`` centred at ``xyz``, turned by ``rpy``."""
    return Part(name, "box", tuple(size), xyz, rpy, mass, label, rgba)


def resting_box(name: str, size: tuple[float, float, float], x: float, y: float, mass: float,
                label: Label, rgba: RGBA, yaw: float = 0.0) -> Part:
    """Axis-aligned (up to yaw) box whose bottom face lies on the table."""
    return box(name, size, (x, y, size[2] / 2.0), mass, label, rgba, (0.0, 0.0, yaw))


def upright_cylinder(name: str, radius: float, length: float, x: float, y: float, z0: float,
                     mass: float, label: Label, rgba: RGBA) -> Part:
    """Vertical cylinder whose bottom face is at height ``z0``."""
    return Part(name, "cylinder", (radius, length), (x, y, z0 + length / 2.0), _ZERO, mass,
                label, rgba)


def side_handle(prefix: str, x_attach: float, z_low: float, z_high: float, reach: float,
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
        box(f"{prefix}_upper", (strut_len, width, bar), (x_strut, 0.0, z_high - bar / 2.0),
            mass * strut_len / total_len, "human", rgba),
        box(f"{prefix}_grip", (bar, width, grip_len), (x_grip, 0.0, (z_low + z_high) / 2.0),
            mass * grip_len / total_len, "human", rgba),
        box(f"{prefix}_lower", (strut_len, width, bar), (x_strut, 0.0, z_low + bar / 2.0),
            mass * strut_len / total_len, "human", rgba),
    ]


def ring(prefix: str, centre_xy: tuple[float, float], outer_x: float, outer_y: float,
         bar: float, thickness: float, mass: float, label: Label, rgba: RGBA) -> list[Part]:
    """Rectangular ring of four boxes lying flat on the table (a finger loop)."""
    cx, cy = centre_xy
    side_len = outer_y - 2.0 * bar
    total_len = 2.0 * outer_x + 2.0 * side_len
    m_end = mass * outer_x / total_len
    m_side = mass * side_len / total_len
    return [
        resting_box(f"{prefix}_front", (bar, outer_y, thickness),
                    cx + outer_x / 2.0 - bar / 2.0, cy, m_end, label, rgba),
        resting_box(f"{prefix}_back", (bar, outer_y, thickness),
                    cx - outer_x / 2.0 + bar / 2.0, cy, m_end, label, rgba),
        resting_box(f"{prefix}_left", (outer_x - 2.0 * bar, bar, thickness),
                    cx, cy + outer_y / 2.0 - bar / 2.0, m_side, label, rgba),
        resting_box(f"{prefix}_right", (outer_x - 2.0 * bar, bar, thickness),
                    cx, cy - outer_y / 2.0 + bar / 2.0, m_side, label, rgba),
    ]


def sloping_bar_pitch(start_z: float, length: float, thickness: float) -> float:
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
