"""The household object library: 15 categories of items and tools, a few instances each.

Each category has a builder that lays out its labelled parts (`executive.sim.parts`) from one
instance's parameters, and a table of those parameters per instance; `make_object` builds an
instance with its object frame below the centre of mass.

Design rules
------------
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
from collections.abc import Callable

import numpy as np

from executive.sim.parts import (
    RGBA,
    ObjectModel,
    Part,
    box,
    resting_box,
    ring,
    side_handle,
    sloping_bar_pitch,
    upright_cylinder,
)

__all__ = [
    "CATEGORIES",
    "HUMAN_PART_OF",
    "UnknownObjectError",
    "instances_of",
    "make_object",
]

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


# --------------------------------------------------------------------------------------------
# Category builders. Each takes one instance's parameters and returns the parts in an
# arbitrary horizontal placement; make_object recentres them under the centre of mass.
# --------------------------------------------------------------------------------------------


def _build_mug(r: float, h: float, m_body: float, reach: float, m_handle: float,
               body_rgba: RGBA) -> list[Part]:
    """Mug: solid upright body (robot, <= 65 mm across) and a side loop handle (human).

    The hollow body is modelled solid; the robot grasps it across its diameter.
    """
    parts = [upright_cylinder("body", r, h, 0.0, 0.0, 0.0, m_body, "robot", body_rgba)]
    parts += side_handle("handle", r, 0.22 * h, 0.82 * h, reach, 0.009, 0.014, m_handle,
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
        resting_box("handle", handle, 0.0, 0.0, m_handle, "human", handle_rgba),
        resting_box("blade", blade, handle[0] / 2.0 + blade[0] / 2.0, 0.0, m_blade, "robot",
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
        resting_box("handle", handle, 0.0, 0.0, m_handle, "human", handle_rgba),
        Part("shaft", "cylinder", (r_shaft, l_shaft), (handle[0] / 2.0 + l_shaft / 2.0, 0.0,
             z_axis), (0.0, math.pi / 2.0, 0.0), m_shaft, "robot", _STEEL),
    ]


def _build_hammer(head: tuple[float, float, float], m_head: float,
                  handle: tuple[float, float, float], m_handle: float,
                  handle_rgba: RGBA) -> list[Part]:
    """Hammer lying flat: steel head box (robot, grasped across its face-to-face width)
    and a handle box (human); both rest on the table."""
    return [
        resting_box("head", head, 0.0, 0.0, m_head, "robot", _DARK_STEEL),
        resting_box("handle", handle, -head[0] / 2.0 - handle[0] / 2.0 + 0.002, 0.0, m_handle,
                    "human", handle_rgba),
    ]


def _build_spatula(handle: tuple[float, float, float], m_handle: float,
                   head: tuple[float, float, float], m_head: float, rgba: RGBA) -> list[Part]:
    """Spatula: handle box (human) and a flat head (robot).

    The head is 9-10 mm thick (real: ~2 mm) and mounted at the handle's mid-height, so it
    is held clear of the table and can be grasped across its width from above.
    """
    return [
        resting_box("handle", handle, 0.0, 0.0, m_handle, "human", rgba),
        box("head", head, (handle[0] / 2.0 + head[0] / 2.0 - 0.003, 0.0, handle[2] / 2.0),
            m_head, "robot", rgba),
    ]


def _build_spoon(r_bowl: float, h_bowl: float, m_bowl: float,
                 handle: tuple[float, float, float], m_handle: float, rgba: RGBA) -> list[Part]:
    """Spoon: bowl (robot) modelled as a solid disc 26 mm tall so it can be grasped above the
    table, and a flat handle box (human); both rest on the table."""
    return [
        upright_cylinder("bowl", r_bowl, h_bowl, 0.0, 0.0, 0.0, m_bowl, "robot", rgba),
        resting_box("handle", handle, -r_bowl - handle[0] / 2.0 + 0.004, 0.0, m_handle, "human",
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
        resting_box("handle", handle, 0.0, 0.0, m_handle, "human", _STEEL),
        resting_box("head", head, x_head, 0.0, m_head - 2.0 * m_jaw, "robot", _STEEL),
        resting_box("jaw_left", jaw, x_jaw, y_jaw, m_jaw, "robot", _STEEL),
        resting_box("jaw_right", jaw, x_jaw, -y_jaw, m_jaw, "robot", _STEEL),
    ]


def _build_frying_pan(r: float, n_wall: int, wall_t: float, wall_h: float, base_t: float,
                      m_base: float, m_wall: float, handle: tuple[float, float, float],
                      m_handle: float, pan_rgba: RGBA, handle_rgba: RGBA) -> list[Part]:
    """Frying pan: base disc and a wall of ``n_wall`` boxes (robot; a wall segment is grasped
    across its thickness from above) and a handle (human) cantilevered at rim height."""
    parts = [upright_cylinder("base", r - wall_t / 2.0, base_t, 0.0, 0.0, 0.0, m_base, "robot",
                              pan_rgba)]
    seg_len = 2.0 * r * math.sin(math.pi / n_wall) * 1.04  # slight overlap closes the corners
    r_mid = r - wall_t / 2.0
    for k in range(n_wall):
        # Offset by half a segment so no wall box sits where the handle joins (+x).
        ang = 2.0 * math.pi * (k + 0.5) / n_wall
        parts.append(box(f"wall_{k:02d}", (wall_t, seg_len, wall_h),
                         (r_mid * math.cos(ang), r_mid * math.sin(ang), wall_h / 2.0),
                         m_wall / n_wall, "robot", pan_rgba, (0.0, 0.0, ang)))
    parts.append(box("handle", handle, (r - 0.004 + handle[0] / 2.0, 0.0,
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
        resting_box("handle", handle, 0.0, 0.0, m_handle, "human", rgba),
        resting_box("neck", neck, x_neck, 0.0, m_neck, "robot", rgba),
        resting_box("head", head, x_head, 0.0, m_head, "robot", rgba),
        box("bristles", bristles, (x_head, 0.0, head[2] + bristles[2] / 2.0 - 0.001),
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
        resting_box("handle", handle, 0.0, 0.0, m_handle, "human", _WOOD),
        resting_box("ferrule", ferrule, x_ferrule, 0.0, m_ferrule, "robot", _STEEL),
        resting_box("bristles", bristles, x_bristles, 0.0, m_bristles, "robot", _TAN_BRISTLE),
    ]


def _build_ladle(r_bowl: float, h_bowl: float, m_bowl: float, handle_len: float,
                 handle_w: float, handle_t: float, m_handle: float,
                 handle_rgba: RGBA) -> list[Part]:
    """Ladle: bowl (robot, modelled solid, <= 65 mm across) resting on the table and a handle
    (human) sloping from the rim down to the table, where its tip rests."""
    start_x = r_bowl - 0.006
    start_z = h_bowl - handle_t / 2.0
    pitch = sloping_bar_pitch(start_z, handle_len, handle_t)
    cx = start_x + 0.5 * handle_len * math.cos(pitch)
    cz = start_z - 0.5 * handle_len * math.sin(pitch)
    return [
        upright_cylinder("bowl", r_bowl, h_bowl, 0.0, 0.0, 0.0, m_bowl, "robot", _STEEL),
        box("handle", (handle_len, handle_w, handle_t), (cx, 0.0, cz), m_handle, "human",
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
        resting_box("pivot", pivot, 0.0, 0.0, m_pivot, "robot", _DARK_STEEL),
        box("blades", blades, (x_back + blades[0] / 2.0, 0.0, z_blades), m_blades, "robot",
            _STEEL),
    ]
    cx = x_back - loop_x / 2.0 + loop_bar
    gap = 0.002
    parts += ring("loop_a", (cx, loop_y / 2.0 + gap / 2.0), loop_x, loop_y, loop_bar, loop_t,
                  m_loop, "human", loop_rgba)
    parts += ring("loop_b", (cx, -loop_y / 2.0 - gap / 2.0), loop_x, loop_y, loop_bar, loop_t,
                  m_loop, "human", loop_rgba)
    return parts


def _build_flashlight(grip: tuple[float, float, float], m_grip: float, r_head: float,
                      l_head: float, m_head: float, rgba: RGBA) -> list[Part]:
    """Flashlight lying down: flat-sided grip box (human; flat so it cannot roll) and a round
    head (robot) whose lowest line also touches the table."""
    return [
        resting_box("grip", grip, 0.0, 0.0, m_grip, "human", rgba),
        Part("head", "cylinder", (r_head, l_head), (grip[0] / 2.0 + l_head / 2.0 - 0.003, 0.0,
             r_head), (0.0, math.pi / 2.0, 0.0), m_head, "robot", rgba),
    ]


def _build_bottle(r_body: float, h_body: float, m_body: float, r_shoulder: float,
                  h_shoulder: float, m_shoulder: float, r_neck: float, h_neck: float,
                  m_neck: float, r_cap: float, h_cap: float, m_cap: float, body_rgba: RGBA,
                  cap_rgba: RGBA) -> list[Part]:
    """Bottle standing upright: body (human), shoulder, neck and cap (robot)."""
    z = 0.0
    parts = [upright_cylinder("body", r_body, h_body, 0.0, 0.0, z, m_body, "human", body_rgba)]
    z += h_body
    parts.append(upright_cylinder("shoulder", r_shoulder, h_shoulder, 0.0, 0.0, z - 0.001,
                                  m_shoulder, "robot", body_rgba))
    z += h_shoulder - 0.001
    parts.append(upright_cylinder("neck", r_neck, h_neck, 0.0, 0.0, z - 0.001, m_neck, "robot",
                                  body_rgba))
    z += h_neck - 0.001
    parts.append(upright_cylinder("cap", r_cap, h_cap, 0.0, 0.0, z - 0.001, m_cap, "robot",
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
        upright_cylinder("body", r, h, 0.0, 0.0, 0.0, m_body, "robot", body_rgba),
        upright_cylinder("lid", r_lid, lid_t, 0.0, 0.0, h - 0.001, 0.03, "robot", body_rgba),
        box("lid_knob", knob, (0.0, 0.0, h + lid_t - 0.002 + knob[2] / 2.0), 0.012, "robot",
            handle_rgba),
        box("spout", (spout_len, spout_t, spout_t), (cx, 0.0, cz), m_spout, "robot", body_rgba,
            (0.0, spout_pitch, 0.0)),
    ]
    parts += side_handle("handle", r, 0.25 * h, 0.9 * h, reach, 0.016, 0.022, m_handle,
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
