"""The object families: one builder per family, and how a seed picks its family.

Each builder takes a seeded generator and the object's name and returns its links (the base
link first) and the words of its description.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from executive.sim.gen_meshes import (
    cup_profile,
    prism,
    revolve,
    sweep,
    torus,
    unit_section,
    wall_band,
)
from executive.sim.gen_model import Link, Solid
from executive.sim.gen_parts import bar, draw_handle, lying_handle, mesh_solid, pick, uniform

__all__ = [
    "FAMILIES",
    "FAMILY_BUILDERS",
    "HEAVY_HEAD_FAMILIES",
    "family_of",
    "parse_families",
]

_Built = tuple[list[Link], str]


def _spatula(rng: np.random.Generator, name: str) -> _Built:
    h = draw_handle(rng)
    blade_material = pick(rng, ("steel", "plastic", "wood"))
    lo, hi = {"steel": (0.002, 0.004), "plastic": (0.004, 0.010), "wood": (0.006, 0.015)}[
        blade_material]
    t = uniform(rng, lo, hi)
    blade = (uniform(rng, 0.06, 0.12), uniform(rng, 0.04, 0.09), t)
    neck_len = uniform(rng, 0.015, 0.04)
    neck_w = uniform(rng, 0.010, 0.020)
    # a turner's blade is offset down to the table; an in-line one sits on the handle's
    # middle plane, so the tool rests tilted on the handle's butt and the blade's edge
    offset = bool(rng.random() < 0.5)
    o = lying_handle(h)
    x_blade = neck_len
    z = t / 2.0 if offset else h.thickness / 2.0
    neck = bar(o, (x_blade + 0.004, 0.0, z), neck_w, max(t, 0.003), blade_material)
    plate = Solid("box", blade_material, blade, (x_blade + blade[0] / 2.0, 0.0, z))
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")]),
             Link("neck", "robot", [neck]), Link("blade", "robot", [plate])]
    return links, (f"{h.describe()}; {'offset' if offset else 'in-line'} {blade_material} "
                   f"blade {blade[0] * 100:.1f} x {blade[1] * 100:.1f} cm, "
                   f"{t * 1000:.1f} mm thick")


def _knife(rng: np.random.Generator, name: str) -> _Built:
    h = draw_handle(rng, diameter=(0.015, 0.030), sections=("flat", "flat", "round"))
    L = uniform(rng, 0.08, 0.20)
    W = uniform(rng, 0.015, 0.045)
    t = uniform(rng, 0.0015, 0.004)
    bolster = uniform(rng, 0.006, 0.015)
    point = uniform(rng, 0.15, 0.45)  # how far down the spine the point sits, of W
    o = lying_handle(h)
    x0 = bolster
    outline = [(x0, -W / 2.0), (x0 + 0.7 * L, -W / 2.0), (x0 + L, W / 2.0 - point * W),
               (x0 + L, W / 2.0 - point * W + 0.001), (x0 + 0.85 * L, W / 2.0), (x0, W / 2.0)]
    # the blade on the handle's middle plane: a knife rests on its handle and the blade's tip
    z = h.thickness / 2.0
    blade = prism(outline, z - t / 2.0, z + t / 2.0, f"{name} blade")
    guard = bar(o, (x0 + 0.003, 0.0, z), min(W, h.width) * 0.8,
                max(h.thickness * 0.5, t), "steel")
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")]),
             Link("bolster", "robot", [guard]),
             Link("blade", "robot", [mesh_solid(blade, "steel")])]
    return links, (f"{h.describe()}; steel blade {L * 100:.1f} x {W * 1000:.0f} mm, "
                   f"{t * 1000:.1f} mm thick")


def _paddle(rng: np.random.Generator, name: str) -> _Built:
    h = draw_handle(rng, sections=("flat", "flat", "round"))
    r = uniform(rng, 0.045, 0.09)
    t = uniform(rng, 0.006, 0.015)
    material = pick(rng, ("wood", "plastic", "rubber"))
    neck_len = uniform(rng, 0.0, 0.03)
    inline = bool(rng.random() < 0.5)  # the disc on the handle's middle plane, or the table
    o = lying_handle(h)
    x_c = neck_len + r
    z = max(t, h.thickness) / 2.0 if inline else t / 2.0
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")])]
    if neck_len > 0.008:
        links.append(Link("neck", "robot", [bar(o, (neck_len + 0.004, 0.0, z),
                                                  0.6 * h.width, max(t, 0.6 * h.thickness),
                                                  h.material)]))
    else:  # the disc takes the handle directly: overlap it a few mm
        x_c = r - 0.004
    links.append(Link("disc", "robot", [Solid("cylinder", material, (r, t), (x_c, 0.0, z))]))
    return links, f"{h.describe()}; {material} disc {2 * r * 100:.1f} cm, {t * 1000:.0f} mm thick"


def _lid(rng: np.random.Generator, name: str) -> _Built:
    R = uniform(rng, 0.06, 0.11)
    dome = uniform(rng, 0.012, 0.035)
    t = uniform(rng, 0.003, 0.006)
    material = pick(rng, ("glass", "plastic", "steel"))
    h = draw_handle(rng, length=(0.08, min(0.12, 1.6 * R)), diameter=(0.015, 0.025),
                    profiles=("straight", "curved"))
    post_h = uniform(rng, 0.012, 0.025)
    n = 24
    rr = np.linspace(0.0, 1.0, n)
    outer = [(R * s, dome * (1.0 - s * s)) for s in rr]
    inner = [((R - t) * s, (dome - t) * (1.0 - s * s)) for s in rr[::-1]]
    # from the apex outside down to the rim, across the rim and back up the inside
    profile = [(0.0, dome), *outer[1:], *inner]
    shell = revolve(profile, f"{name} lid")
    z_bar = dome + post_h + h.thickness / 2.0
    half = h.length / 2.0 - 0.012
    o = np.array([h.length / 2.0, 0.0, z_bar])
    posts = []
    for x in (-half, half):
        z_surface = dome * (1.0 - (x / R) ** 2) - 0.003
        posts.append(bar((x, 0.0, z_surface), (x, 0.0, z_bar), 0.010, 0.010, h.material,
                         round_=True, overlap=0.0))
    links = [Link("handle", "human", [h.solid(o, f"{name} handle"), *posts]),
             Link("lid", "robot", [mesh_solid(shell, material)])]
    return links, (f"{material} domed lid {2 * R * 100:.1f} cm, {t * 1000:.1f} mm shell; bar "
                   f"{h.describe()}")


def _mallet(rng: np.random.Generator, name: str) -> _Built:
    # a flat section: a round handle in line with a ball would roll on the table
    h = draw_handle(rng, length=(0.10, 0.20), diameter=(0.015, 0.030), sections=("flat",))
    material = pick(rng, ("steel", "brass"))
    r = uniform(rng, 0.015, 0.026)  # 0.1-0.6 kg
    neck_len = uniform(rng, 0.010, 0.030)
    neck_r = uniform(rng, 0.005, 0.009)
    o = lying_handle(h)
    handle = Link("handle", "human", [h.solid(o, f"{name} handle")])
    while True:  # a heavy head: heavier than the handle, whatever the draws
        head = Solid("sphere", material, (r,), (neck_len + r, 0.0, r))
        if head.mass > 1.2 * handle.mass:
            break
        r *= 1.05
    neck = bar(o, (neck_len + 0.3 * r, 0.0, r), 2.0 * neck_r, 2.0 * neck_r, h.material,
               round_=True)
    links = [handle, Link("neck", "robot", [neck]), Link("head", "robot", [head])]
    return links, f"{h.describe()}; {material} ball head {2 * r * 1000:.0f} mm"


def _cup(rng: np.random.Generator, name: str) -> _Built:
    rb = uniform(rng, 0.028, 0.042)
    rt = rb * uniform(rng, 1.0, 1.2)
    H = uniform(rng, 0.07, 0.12)
    wall = uniform(rng, 0.002, 0.005)
    base = uniform(rng, 0.003, 0.008)
    material = pick(rng, ("ceramic", "plastic", "glass"))
    cut = H * uniform(rng, 0.55, 0.7)
    body = revolve(cup_profile(rb, rt, H, wall, base, z_cut=cut), f"{name} body")
    rim = revolve(wall_band(rb, rt, H, wall, cut - 0.001), f"{name} rim")
    links = [Link("body", "human", [mesh_solid(body, material)]),
             Link("rim", "robot", [mesh_solid(rim, material)])]
    return links, (f"hollow {material} cup {2 * rt * 100:.1f} cm x {H * 100:.1f} cm, "
                   f"{wall * 1000:.1f} mm wall; the person holds the lower body")


def _saucepan(rng: np.random.Generator, name: str) -> _Built:
    R = uniform(rng, 0.06, 0.09)
    H = uniform(rng, 0.045, 0.09)
    wall = uniform(rng, 0.002, 0.004)
    base = uniform(rng, 0.003, 0.006)
    material = pick(rng, ("steel", "aluminium"))
    h = draw_handle(rng, length=(0.12, 0.20), materials=("wood", "plastic", "steel"))
    drop = uniform(rng, 0.004, 0.015)
    pot = revolve(cup_profile(R, R, H, wall, base), f"{name} pot")
    z = H - drop - h.thickness / 2.0
    x_end = -R - 0.012
    # the handle's own frame runs from the butt at -length to its neck end at 0: moved so the
    # neck end meets the bracket, it points away from the pot (-x)
    solid = h.solid((x_end, 0.0, z), f"{name} handle")
    bracket = bar((-R + wall, 0.0, z), (x_end - 0.004, 0.0, z), 0.6 * h.width,
                  min(0.8 * h.thickness, 0.02), material)
    links = [Link("handle", "human", [solid]), Link("bracket", "robot", [bracket]),
             Link("pot", "robot", [mesh_solid(pot, material)])]
    return links, (f"hollow {material} saucepan {2 * R * 100:.1f} cm x {H * 100:.1f} cm, "
                   f"{wall * 1000:.1f} mm wall; {h.describe()}")


def _magnifier(rng: np.random.Generator, name: str) -> _Built:
    h = draw_handle(rng, materials=("plastic", "wood"))
    ri = uniform(rng, 0.025, 0.05)
    w = uniform(rng, 0.004, 0.010)
    th = uniform(rng, 0.006, 0.014)
    frame_material = pick(rng, ("plastic", "steel", "brass"))
    lens = bool(rng.random() < 0.6)
    lens_t = uniform(rng, 0.002, 0.005)
    neck_len = uniform(rng, 0.01, 0.03)
    inline = bool(rng.random() < 0.5)  # the frame on the handle's middle plane, or the table
    o = lying_handle(h)
    ro = ri + w
    cx = neck_len + ro
    z0 = max(0.0, h.thickness / 2.0 - th / 2.0) if inline else 0.0
    ring = [(ri, 0.0), (ro, 0.0), (ro, th), (ri, th), (ri, 0.0)]
    frame = revolve(ring, f"{name} frame", x0=cx, z0=z0)
    neck = bar(o, (neck_len + 0.5 * w, 0.0, z0 + th / 2.0), 0.35 * h.width + 0.004,
               min(th, h.thickness), frame_material)
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")]),
             Link("neck", "robot", [neck]),
             Link("frame", "robot", [mesh_solid(frame, frame_material)])]
    if lens:
        links.append(Link("lens", "robot", [Solid("cylinder", "glass", (ri + 0.0005, lens_t),
                                                  (cx, 0.0, z0 + th / 2.0))]))
    return links, (f"{h.describe()}; {frame_material} ring frame {2 * ro * 100:.1f} cm"
                   + (", glass lens" if lens else ", empty"))


def _fork(rng: np.random.Generator, name: str) -> _Built:
    h = draw_handle(rng, sections=("flat", "flat", "round"))
    n = int(rng.integers(2, 5))
    W = uniform(rng, 0.02, 0.035)
    t = uniform(rng, 0.002, 0.004)
    tine_len = uniform(rng, 0.03, 0.055)
    base_len = uniform(rng, 0.010, 0.020)
    neck_len = uniform(rng, 0.02, 0.05)
    inline = bool(rng.random() < 0.6)  # the tines on the handle's middle plane, or the table
    o = lying_handle(h)
    z = h.thickness / 2.0 if inline else t / 2.0
    neck = bar(o, (neck_len + 0.003, 0.0, z), uniform(rng, 0.008, 0.014), max(t, 0.003), "steel")
    x_base = neck_len + base_len / 2.0
    solids = [Solid("box", "steel", (base_len, W, t), (x_base, 0.0, z))]
    tine_w = min(0.004, W / (2 * n - 1))
    pitch = (W - tine_w) / (n - 1)
    for k in range(n):
        y = -W / 2.0 + tine_w / 2.0 + k * pitch
        solids.append(Solid("box", "steel", (tine_len + 0.002, tine_w, t),
                            (neck_len + base_len + tine_len / 2.0 - 0.001, y, z)))
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")]),
             Link("neck", "robot", [neck]), Link("tines", "robot", solids)]
    return links, f"{h.describe()}; {n} steel tines {tine_len * 1000:.0f} mm"


def _key(rng: np.random.Generator, name: str) -> _Built:
    major = uniform(rng, 0.015, 0.030)
    minor = uniform(rng, 0.003, 0.006)
    material = pick(rng, ("brass", "steel"))
    shank = (uniform(rng, 0.04, 0.08), uniform(rng, 0.006, 0.012), uniform(rng, 0.003, 0.008))
    bit = (uniform(rng, 0.010, 0.020), uniform(rng, 0.006, 0.014))
    bow = torus((-major, 0.0, minor), major, minor, f"{name} bow")
    x0 = -0.5 * minor
    z = shank[2] / 2.0
    shaft = Solid("box", material, (shank[0], shank[1], shank[2]), (x0 + shank[0] / 2.0, 0.0,
                                                                    z))
    teeth = Solid("box", material, (bit[0], bit[1], shank[2]),
                  (x0 + shank[0] - bit[0] / 2.0, -(shank[1] + bit[1]) / 2.0 + 0.001, z))
    links = [Link("bow", "human", [mesh_solid(bow, material)]),
             Link("shank", "robot", [shaft]), Link("bit", "robot", [teeth])]
    return links, (f"{material} key: a loop bow {2 * (major + minor) * 1000:.0f} mm, shank "
                   f"{shank[0] * 1000:.0f} mm")


def _shears(rng: np.random.Generator, name: str) -> _Built:
    a = uniform(rng, 0.014, 0.024)
    aspect = uniform(rng, 0.55, 0.8)
    r = uniform(rng, 0.0025, 0.004)
    bow_material = pick(rng, ("plastic", "steel"))
    blade_len = uniform(rng, 0.06, 0.12)
    blade_w = uniform(rng, 0.012, 0.022)
    blade_t = uniform(rng, 0.003, 0.008)
    shank_len = uniform(rng, 0.01, 0.025)
    b = aspect * a
    gap = 0.002
    bows, shanks = [], []
    for sign in (1.0, -1.0):
        yc = sign * (b + r + gap / 2.0)
        bows.append(mesh_solid(torus((-shank_len - a, yc, r), a, r, f"{name} bow", aspect=aspect),
                               bow_material))
        shanks.append(bar((-shank_len - 0.5 * r, yc, r), (0.0, 0.0, blade_t / 2.0),
                          2.0 * r, 2.0 * r, bow_material))
    pivot = Solid("cylinder", "steel", (0.006, blade_t + 0.002), (0.004, 0.0, blade_t / 2.0))
    outline = [(0.0, -blade_w / 2.0), (blade_len, -0.001), (blade_len, 0.001),
               (0.0, blade_w / 2.0)]
    blades = prism(outline, 0.0, blade_t, f"{name} blades")
    links = [Link("bows", "human", [*bows, *shanks]),
             Link("pivot", "robot", [pivot]),
             Link("blades", "robot", [mesh_solid(blades, "steel")])]
    return links, (f"shears: two {bow_material} bows {2 * a * 1000:.0f} mm, steel blades "
                   f"{blade_len * 1000:.0f} mm")


def _box(rng: np.random.Generator, name: str) -> _Built:
    size = (uniform(rng, 0.10, 0.22), uniform(rng, 0.045, 0.065), uniform(rng, 0.04, 0.09))
    material = pick(rng, ("plastic", "wood"))
    wall = uniform(rng, 0.002, 0.004) if material == "plastic" else uniform(rng, 0.005, 0.010)
    h = draw_handle(rng, length=(0.08, min(0.20, size[0] - 0.01)), diameter=(0.015, 0.025))
    post_h = uniform(rng, 0.015, 0.03)
    z_bar = size[2] + post_h + h.thickness / 2.0
    o = np.array([h.length / 2.0, 0.0, z_bar])
    half = h.length / 2.0 - 0.010
    posts = [bar((x, 0.0, size[2] - 0.002), (x, 0.0, z_bar), 0.010, 0.010, h.material,
                 round_=True, overlap=0.0) for x in (-half, half)]
    shell = Solid("shell_box", material, size, (0.0, 0.0, size[2] / 2.0), wall=wall)
    links = [Link("handle", "human", [h.solid(o, f"{name} handle"), *posts]),
             Link("box", "robot", [shell])]
    return links, (f"closed hollow {material} box {size[0] * 100:.1f} x {size[1] * 100:.1f} x "
                   f"{size[2] * 100:.1f} cm, {wall * 1000:.0f} mm wall; carry {h.describe()}")


def _bottle(rng: np.random.Generator, name: str) -> _Built:
    rb = uniform(rng, 0.025, 0.04)
    hb = uniform(rng, 0.10, 0.20)
    waist = uniform(rng, 0.0, 0.08)
    hs = uniform(rng, 0.015, 0.04)
    rn = uniform(rng, 0.009, 0.015)
    hn = uniform(rng, 0.015, 0.05)
    cap_r = rn + uniform(rng, 0.001, 0.003)
    cap_h = uniform(rng, 0.010, 0.022)
    zs = np.linspace(0.0, hb, 16)
    body_profile = [(0.0, 0.0), *[(rb * (1.0 - waist * math.sin(math.pi * z / hb)), z)
                                  for z in zs], (0.0, hb)]
    body = revolve(body_profile, f"{name} body")
    z0 = hb - 0.001
    ts = np.linspace(0.0, 1.0, 10)
    shoulder = [(rn + (rb - rn) * 0.5 * (1.0 + math.cos(math.pi * s)), z0 + hs * s) for s in ts]
    top = hb + hs + hn
    neck_profile = [(0.0, z0), *shoulder, (rn, top), (0.0, top)]
    neck = revolve(neck_profile, f"{name} neck")
    cap = Solid("cylinder", "plastic", (cap_r, cap_h), (0.0, 0.0, top - 0.002 + cap_h / 2.0))
    links = [Link("body", "human", [mesh_solid(body, "filled")]),
             Link("neck", "robot", [mesh_solid(neck, "filled")]), Link("cap", "robot", [cap])]
    return links, (f"water-filled bottle {2 * rb * 100:.1f} cm x {(top + cap_h) * 100:.1f} cm, "
                   f"neck {2 * rn * 1000:.0f} mm; the person holds the body")


def _mug(rng: np.random.Generator, name: str) -> _Built:
    rb = uniform(rng, 0.03, 0.05)
    rt = rb * uniform(rng, 1.0, 1.12)
    H = uniform(rng, 0.06, 0.12)
    wall = uniform(rng, 0.003, 0.006)
    base = uniform(rng, 0.004, 0.008)
    material = pick(rng, ("ceramic", "steel", "plastic"))
    if material == "steel":
        wall = min(wall, 0.0035)
    reach = uniform(rng, 0.018, 0.035)
    span = H * uniform(rng, 0.45, 0.75)
    centre = H * uniform(rng, 0.45, 0.6)
    t_in = uniform(rng, 0.005, 0.009)  # in the handle's plane
    t_y = uniform(rng, 0.008, 0.016)
    body = revolve(cup_profile(rb, rt, H, wall, base), f"{name} body")
    z_lo = max(centre - span / 2.0, 0.6 * t_in + base)
    z_hi = min(centre + span / 2.0, H - 0.6 * t_in)
    zc, b = (z_lo + z_hi) / 2.0, (z_hi - z_lo) / 2.0

    def wall_x(z: float) -> float:
        return rb + (rt - rb) * z / H - wall / 2.0

    th = np.linspace(0.0, math.pi, 25)
    path = np.stack([[wall_x(zc - b * math.cos(a)) + (reach + wall / 2.0) * math.sin(a), 0.0,
                      zc - b * math.cos(a)] for a in th])
    handle = sweep(path, np.full(len(th), t_in / 2.0), np.full(len(th), t_y / 2.0),
                   unit_section("round"), (0.0, 1.0, 0.0), f"{name} handle")
    links = [Link("handle", "human", [mesh_solid(handle, material)]),
             Link("body", "robot", [mesh_solid(body, material)])]
    return links, (f"hollow {material} mug {2 * rt * 100:.1f} cm x {H * 100:.1f} cm, "
                   f"{wall * 1000:.1f} mm wall, side handle {reach * 1000:.0f} mm out")


def _head(rng: np.random.Generator, kind: str, x0: float, direction: float,
          material: str) -> tuple[Solid, str]:
    """A head starting at x0 and extending along ``direction`` (+1 or -1), on the table."""
    if kind == "ball":
        r = uniform(rng, 0.010, 0.020)
        return Solid("sphere", material, (r,), (x0 + direction * r, 0.0, r)), \
            f"{material} ball {2 * r * 1000:.0f} mm"
    if kind == "block":
        s = (uniform(rng, 0.015, 0.035), uniform(rng, 0.015, 0.035), uniform(rng, 0.015, 0.030))
        return Solid("box", material, s, (x0 + direction * s[0] / 2.0, 0.0, s[2] / 2.0)), \
            f"{material} block {s[0] * 1000:.0f} x {s[1] * 1000:.0f} x {s[2] * 1000:.0f} mm"
    if kind == "disc":
        r, t = uniform(rng, 0.015, 0.035), uniform(rng, 0.005, 0.015)
        return Solid("cylinder", material, (r, t), (x0 + direction * r, 0.0, t / 2.0)), \
            f"{material} disc {2 * r * 1000:.0f} mm"
    s = (uniform(rng, 0.03, 0.07), uniform(rng, 0.02, 0.05), uniform(rng, 0.002, 0.008))
    return Solid("box", material, s, (x0 + direction * s[0] / 2.0, 0.0, s[2] / 2.0)), \
        f"{material} blade {s[0] * 1000:.0f} x {s[1] * 1000:.0f} mm"


def _double_ended(rng: np.random.Generator, name: str) -> _Built:
    h = draw_handle(rng, length=(0.08, 0.16), sections=("flat", "flat", "round"))
    o = lying_handle(h) + [h.length / 2.0, 0.0, 0.0]  # the handle's middle at x = 0
    links = [Link("handle", "human", [h.solid(o, f"{name} handle")])]
    handle_mass = links[0].mass
    words: list[str] = []
    kinds: list[str] = []
    for end, direction in (("a", 1.0), ("b", -1.0)):
        # never a ball at both ends: a dumbbell rolls on the table for ever
        kind = pick(rng, ("block", "disc", "blade") if "ball" in kinds
                    else ("ball", "block", "disc", "blade"))
        kinds.append(kind)
        material = pick(rng, ("steel", "brass", "steel"))
        neck_len = uniform(rng, 0.008, 0.03)
        x_end = direction * h.length / 2.0
        x0 = x_end + direction * neck_len
        head, word = _head(rng, kind, x0, direction, material)
        while head.mass < 0.6 * handle_mass:  # heavy heads: together heavier than the handle
            head = Solid(head.shape, head.material, tuple(v * 1.05 for v in head.size),
                         (x0 + (head.xyz[0] - x0) * 1.05, 0.0, head.xyz[2] * 1.05))
        z_head = head.xyz[2]
        neck = bar((x_end, 0.0, h.thickness / 2.0),
                   (x0 + direction * 0.003, 0.0, min(z_head, h.thickness / 2.0 + 0.02)),
                   0.4 * h.width + 0.003, 0.4 * h.thickness + 0.003, "steel")
        links += [Link(f"neck_{end}", "robot", [neck]), Link(f"head_{end}", "robot", [head])]
        words.append(word)
    return links, f"{h.describe()}; heads: {words[0]} and {words[1]}"


FAMILY_BUILDERS: dict[str, Callable[[np.random.Generator, str], _Built]] = {
    "spatula": _spatula,
    "knife": _knife,
    "paddle": _paddle,
    "lid": _lid,
    "mallet": _mallet,
    "cup": _cup,
    "saucepan": _saucepan,
    "magnifier": _magnifier,
    "fork": _fork,
    "key": _key,
    "shears": _shears,
    "box": _box,
    "bottle": _bottle,
    "mug": _mug,
    "double_ended": _double_ended,
}

FAMILIES: tuple[str, ...] = tuple(FAMILY_BUILDERS)
HEAVY_HEAD_FAMILIES: dict[str, tuple[str, ...]] = {
    # family: the head links that together outweigh the handle by construction
    "mallet": ("head",),
    "double_ended": ("head_a", "head_b"),
}


def parse_families(text: str | None) -> tuple[str, ...]:
    """``"mug, cup"`` -> ("mug", "cup") in `FAMILIES` order; None or empty: all of them.

    Raises
    ------
    ValueError
        For a name that is no family (the message lists them).
    """
    if text is None or not text.strip():
        return FAMILIES
    names = {n.strip().lower().replace("-", "_").replace(" ", "_")
             for n in text.split(",") if n.strip()}
    unknown = sorted(names - set(FAMILIES))
    if unknown:
        raise ValueError(f"unknown famil{'y' if len(unknown) == 1 else 'ies'} "
                         f"{', '.join(unknown)}; known: {', '.join(FAMILIES)}")
    return tuple(f for f in FAMILIES if f in names)


def family_of(seed: int, families: Sequence[str] = FAMILIES) -> str:
    """The family object ``seed`` is drawn from: ``families[seed % len(families)]``."""
    return families[int(seed) % len(families)]
