"""Generates the URDF assets in sim_bridge/assets/ (our own PiPER-X model, the table and the task objects).

The files are committed; this module is where their numbers come from, so a change is made here and the
files regenerated with `python -m sim_bridge.assets_gen` (a test checks the committed files are current).

PiPER-X kinematics (the numbers AgileX publishes in piper_sdk and Piper_ros's description package; metres /
radians):
  joint1  z = 0.123 above the base, yaw about z
  joint2  rpy (1.5708, -0.13586, 3.1416) on joint1's frame, shoulder pitch about z: the upper arm lies along
          link2's +x, pointing back (and 7.8 deg up) at joint2 = 0 and forward at joint2 = pi
  joint3  x = 0.28503 along the upper arm, elbow pitch about z. Our frame puts the forearm along link3's +x:
          rpy yaw = -102.78 deg (the SDK's theta offset) - 90 deg, so at joint2 = joint3 = 0 the arm is
          folded (the PiPER rest pose) and joint3 < 0 opens the elbow
  joint4  x = 0.27264 along the forearm, forearm roll about x
  joint5  (0.076857, 0.000624, 0), wrist pitch about z
  joint6  x = 0.035, flange roll about x
Link geometry is boxes and cylinders with box-formula inertias; the gripper is two prismatic fingers, each
0..0.035 m, so the opening (their sum) is 0..0.07 m. A fixed `wrist_camera` link marks the camera's eye,
above and behind the gripper body, looking along the fingers: outside every link's geometry (an eye inside
a link makes the TINY renderer take seconds per frame). A fixed `tcp` link sits between the fingertips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ASSETS_DIR", "generate", "write_all", "ARM_LINK_MASSES"]

ASSETS_DIR = Path(__file__).resolve().parent / "assets"

#: Joint limits: the SDK limits the PiPER-X controller enforces (rad; the fingers in metres).
JOINT_LIMITS = {
    "joint1": (-2.6179, 2.6179),
    "joint2": (0.0, 3.14),
    "joint3": (-2.967, 0.0),
    "joint4": (-1.553343, 1.553343),
    "joint5": (-1.553343, 1.553343),
    "joint6": (-2.0944, 2.0944),
}
FINGER_STROKE = 0.035  # per finger; opening = sum of the two = 0 .. 0.07 m
EFFORT = {"joint1": 60, "joint2": 80, "joint3": 60, "joint4": 20, "joint5": 20, "joint6": 10}
VELOCITY = {"joint1": 3.0, "joint2": 3.0, "joint3": 3.0, "joint4": 4.0, "joint5": 4.0, "joint6": 4.0}
ARM_LINK_MASSES = {
    "base_link": 1.2, "link1": 0.7, "link2": 0.9, "link3": 0.55, "link4": 0.3, "link5": 0.25, "link6": 0.35,
    "finger1": 0.03, "finger2": 0.03,
}

GREY = (0.62, 0.64, 0.67, 1.0)
DARK = (0.18, 0.19, 0.21, 1.0)
SILVER = (0.80, 0.81, 0.83, 1.0)
BLACK = (0.05, 0.05, 0.05, 1.0)


def _f(x: float) -> str:
    text = f"{x:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


@dataclass(frozen=True)
class Shape:
    kind: str  # box | cylinder | sphere
    size: tuple[float, ...]  # box (x, y, z); cylinder (radius, length); sphere (radius,)
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = GREY
    collide: bool = True

    def geometry(self) -> str:
        if self.kind == "box":
            return f'<box size="{_v(*self.size)}"/>'
        if self.kind == "cylinder":
            return f'<cylinder radius="{_f(self.size[0])}" length="{_f(self.size[1])}"/>'
        return f'<sphere radius="{_f(self.size[0])}"/>'

    def xml(self, material: str) -> str:
        origin = f'<origin xyz="{_v(*self.xyz)}" rpy="{_v(*self.rpy)}"/>'
        out = (f"    <visual>{origin}<geometry>{self.geometry()}</geometry>"
               f'<material name="{material}"><color rgba="{_v(*self.rgba)}"/></material></visual>\n')
        if self.collide:
            out += f"    <collision>{origin}<geometry>{self.geometry()}</geometry></collision>\n"
        return out

    def box_extent(self) -> tuple[float, float, float]:
        """Extents along the shape's own axes (a cylinder's length along its z)."""
        if self.kind == "box":
            return self.size  # type: ignore[return-value]
        if self.kind == "cylinder":
            return (2 * self.size[0], 2 * self.size[0], self.size[1])
        return (2 * self.size[0],) * 3


def _inertia(mass: float, shape: Shape) -> str:
    """Inertial block: the mass at the shape's centre with the shape's solid inertia (box or cylinder)."""
    if shape.kind == "cylinder":
        r, length = shape.size
        ixx = iyy = mass * (3 * r * r + length * length) / 12
        izz = mass * r * r / 2
    elif shape.kind == "sphere":
        ixx = iyy = izz = 2 * mass * shape.size[0] ** 2 / 5
    else:
        x, y, z = shape.size
        ixx, iyy, izz = mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12
    return (f'    <inertial><origin xyz="{_v(*shape.xyz)}" rpy="{_v(*shape.rpy)}"/><mass value="{_f(mass)}"/>'
            f'<inertia ixx="{ixx:.3e}" ixy="0" ixz="0" iyy="{iyy:.3e}" iyz="0" izz="{izz:.3e}"/></inertial>\n')


def _link(name: str, mass: float, shapes: list[Shape], inertia_shape: Shape | None = None) -> str:
    if mass > 0:
        body = _inertia(mass, inertia_shape or shapes[0])
    else:  # static (loaded with a fixed base): PyBullet treats mass 0 as immovable
        body = ('    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0"/>'
                '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>\n')
    for i, shape in enumerate(shapes):
        body += shape.xml(f"{name}_m{i}")
    return f'  <link name="{name}">\n{body}  </link>\n'


def _empty_link(name: str) -> str:
    # A marker frame: tiny mass so PyBullet keeps it as a link of its own.
    return (f'  <link name="{name}">\n    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/>'
            f'<inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>\n  </link>\n')


def _joint(name: str, kind: str, parent: str, child: str, xyz=(0, 0, 0), rpy=(0, 0, 0), axis=(0, 0, 1),
           limit: tuple[float, float] | None = None, effort: float = 0.0, velocity: float = 0.0,
           damping: float = 0.0) -> str:
    out = (f'  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/><child link="{child}"/>\n'
           f'    <origin xyz="{_v(*xyz)}" rpy="{_v(*rpy)}"/>\n')
    if kind != "fixed":
        out += f'    <axis xyz="{_v(*axis)}"/>\n'
        out += (f'    <limit lower="{_f(limit[0])}" upper="{_f(limit[1])}" effort="{_f(effort)}" '
                f'velocity="{_f(velocity)}"/>\n')
        out += f'    <dynamics damping="{_f(damping)}" friction="0"/>\n'
    return out + "  </joint>\n"


# ---- the arm ---------------------------------------------------------------------------------------------
J3_YAW = -math.radians(102.78) - math.pi / 2
UPPER_ARM = 0.28503
FOREARM = 0.27264
J5_XYZ = (0.076857, 0.000624, 0.0)
J6_X = 0.035
# link6's frame: x out of the flange, z along the finger travel (parallel to the wrist pitch axis at
# joint4 = joint6 = 0), -y is "up" (world up with the arm stretched forward at joint1 = joint4 = 0).
GRIPPER_BODY = (0.06, 0.04, 0.09)  # link6 body along x (flange outwards), y (up/down), z (finger travel)
FINGER = (0.07, 0.02, 0.01)  # finger box: length along x, depth along y, thickness along z (travel)
CAMERA_EYE = (0.045, -0.065, 0.0)  # in link6: 4.5 cm above the gripper body's top face, 4.5 cm out of the flange
CAMERA_PITCH = math.radians(25)  # looks down towards the fingertips
# wrist_camera frame: x = viewing direction, z = image up; rpy = Rz(pitch) Rx(90 deg) on link6.
CAMERA_RPY = (math.pi / 2, 0.0, CAMERA_PITCH)
TCP_X = GRIPPER_BODY[0] + FINGER[0] - 0.015


def piper_x_urdf() -> str:
    m = ARM_LINK_MASSES
    parts = ['<?xml version="1.0"?>\n',
             "<!-- fan_ros's own PiPER-X model; generated by sim_bridge/assets_gen.py (edit that, not this). -->\n",
             '<robot name="piper_x">\n']
    parts.append(_link("base_link", m["base_link"], [
        Shape("cylinder", (0.05, 0.06), (0, 0, 0.03), rgba=DARK)]))
    parts.append(_joint("joint1", "revolute", "base_link", "link1", xyz=(0, 0, 0.123),
                        limit=JOINT_LIMITS["joint1"], effort=EFFORT["joint1"], velocity=VELOCITY["joint1"],
                        damping=0.1))
    parts.append(_link("link1", m["link1"], [
        Shape("cylinder", (0.045, 0.063), (0, 0, -0.0315), rgba=GREY),
        Shape("cylinder", (0.04, 0.09), (0, 0, 0), (math.pi / 2, 0, 0), rgba=SILVER)]))
    parts.append(_joint("joint2", "revolute", "link1", "link2", rpy=(1.5708, -0.13586, 3.1416),
                        limit=JOINT_LIMITS["joint2"], effort=EFFORT["joint2"], velocity=VELOCITY["joint2"],
                        damping=0.1))
    parts.append(_link("link2", m["link2"], [
        Shape("box", (UPPER_ARM - 0.05, 0.05, 0.05), (UPPER_ARM / 2, 0, 0), rgba=GREY),
        Shape("cylinder", (0.035, 0.07), (UPPER_ARM, 0, 0), rgba=SILVER)]))
    parts.append(_joint("joint3", "revolute", "link2", "link3", xyz=(UPPER_ARM, 0, 0), rpy=(0, 0, J3_YAW),
                        limit=JOINT_LIMITS["joint3"], effort=EFFORT["joint3"], velocity=VELOCITY["joint3"],
                        damping=0.1))
    parts.append(_link("link3", m["link3"], [
        Shape("box", (FOREARM - 0.06, 0.04, 0.04), (FOREARM / 2, 0, 0.0), rgba=GREY)]))
    parts.append(_joint("joint4", "revolute", "link3", "link4", xyz=(FOREARM, 0, 0), axis=(1, 0, 0),
                        limit=JOINT_LIMITS["joint4"], effort=EFFORT["joint4"], velocity=VELOCITY["joint4"],
                        damping=0.05))
    parts.append(_link("link4", m["link4"], [
        Shape("cylinder", (0.028, J5_XYZ[0]), (J5_XYZ[0] / 2 - 0.01, 0, 0), (0, math.pi / 2, 0), rgba=SILVER)]))
    parts.append(_joint("joint5", "revolute", "link4", "link5", xyz=J5_XYZ,
                        limit=JOINT_LIMITS["joint5"], effort=EFFORT["joint5"], velocity=VELOCITY["joint5"],
                        damping=0.05))
    parts.append(_link("link5", m["link5"], [
        Shape("cylinder", (0.027, 0.06), (0, 0, 0), rgba=DARK),
        Shape("box", (J6_X, 0.035, 0.035), (J6_X / 2 + 0.005, 0, 0), rgba=DARK)]))
    parts.append(_joint("joint6", "revolute", "link5", "link6", xyz=(J6_X, 0, 0), axis=(1, 0, 0),
                        limit=JOINT_LIMITS["joint6"], effort=EFFORT["joint6"], velocity=VELOCITY["joint6"],
                        damping=0.05))
    gx, gy, gz = GRIPPER_BODY
    parts.append(_link("link6", m["link6"], [
        Shape("box", GRIPPER_BODY, (gx / 2, 0, 0), rgba=BLACK),
        # the camera housing, behind the eye (visual only): the eye itself stays outside it
        Shape("box", (0.02, 0.02, 0.05), (CAMERA_EYE[0] - 0.02, CAMERA_EYE[1] + 0.012, 0), rgba=SILVER,
              collide=False)]))
    fx, fy, fz = FINGER
    for i, side in ((1, 1.0), (2, -1.0)):
        parts.append(_joint(f"gripper_finger{i}", "prismatic", "link6", f"finger{i}", xyz=(gx, 0, 0),
                            axis=(0, 0, side), limit=(0.0, FINGER_STROKE), effort=20, velocity=0.1, damping=1.0))
        parts.append(_link(f"finger{i}", m[f"finger{i}"], [
            Shape("box", FINGER, (fx / 2, 0, side * fz / 2), rgba=SILVER)]))
    parts.append(_joint("tcp_joint", "fixed", "link6", "tcp", xyz=(TCP_X, 0, 0)))
    parts.append(_empty_link("tcp"))
    parts.append(_joint("wrist_camera_joint", "fixed", "link6", "wrist_camera", xyz=CAMERA_EYE,
                        rpy=CAMERA_RPY))
    parts.append(_empty_link("wrist_camera"))
    parts.append("</robot>\n")
    return "".join(parts)


# ---- the scene ---------------------------------------------------------------------------------------------
TABLE_HEIGHT = 0.75
TABLE_SIZE = (1.0, 1.3, 0.04)  # x (depth), y (width), top thickness
TABLE_X = 0.35  # table centre x (the arms stand near its back edge at x = 0)


def _single(name: str, mass: float, shapes: list[Shape], inertia_shape: Shape | None = None,
            comment: str = "") -> str:
    return ('<?xml version="1.0"?>\n'
            f"<!-- {comment}generated by sim_bridge/assets_gen.py (edit that, not this). -->\n"
            f'<robot name="{name}">\n{_link("base", mass, shapes, inertia_shape)}</robot>\n')


def table_urdf() -> str:
    sx, sy, sz = TABLE_SIZE
    wood = (0.55, 0.42, 0.30, 1.0)
    shapes = [Shape("box", TABLE_SIZE, (0, 0, -sz / 2), rgba=wood)]
    leg = TABLE_HEIGHT - sz
    for dx in (-1, 1):
        for dy in (-1, 1):
            shapes.append(Shape("box", (0.05, 0.05, leg), (dx * (sx / 2 - 0.05), dy * (sy / 2 - 0.05), -sz - leg / 2),
                                rgba=(0.35, 0.27, 0.2, 1.0)))
    return _single("table", 0.0, shapes, comment="Table, origin at the centre of its top surface (loaded fixed); ")


def floor_urdf() -> str:
    return _single("floor", 0.0, [Shape("box", (6.0, 6.0, 0.02), (0, 0, -0.01), rgba=(0.42, 0.45, 0.48, 1.0))],
                   comment="Floor, top surface at z = 0 (loaded fixed); ")


CUBE = 0.04
COLA = (0.024, 0.12)  # a slim can: 2.2 cm clear of the open gripper (0.07 m) across its 4.8 cm
BOWL_RADIUS, BOWL_HEIGHT, BOWL_WALL = 0.07, 0.05, 0.008
BOWL_FLOOR_R = 0.045  # the floor disc's radius; the wall slabs stand on its rim, leaning out 20 deg
BUTTON_BASE = (0.08, 0.08, 0.03)
BUTTON_CAP = (0.025, 0.015)
BUTTON_TRAVEL = 0.01


def cube_urdf() -> str:
    return _single("cube", 0.08, [Shape("box", (CUBE,) * 3, rgba=(0.85, 0.15, 0.12, 1.0))],
                   comment="A 4 cm cube, origin at its centre; ")


def cola_urdf() -> str:
    return _single("cola", 0.15, [
        Shape("cylinder", COLA, rgba=(0.75, 0.05, 0.08, 1.0)),
        Shape("cylinder", (COLA[0] * 0.98, 0.012), (0, 0, COLA[1] / 2 - 0.004), rgba=SILVER, collide=False)],
        comment=f"A cola can (r {COLA[0] * 100:g} cm, h {COLA[1] * 100:g} cm), origin at its centre; ")


def bowl_urdf() -> str:
    """A bowl-like shape: a disc and a ring of 12 slanted wall slabs (a compound of boxes, convex pieces)."""
    color = (0.95, 0.85, 0.35, 1.0)
    shapes = [Shape("cylinder", (BOWL_FLOOR_R, 0.01), (0, 0, 0.005), rgba=color)]
    n = 12
    slant = math.radians(20)  # walls lean outwards
    for i in range(n):
        a = 2 * math.pi * i / n
        r = BOWL_FLOOR_R + BOWL_HEIGHT / 2 * math.sin(slant) + BOWL_WALL / 2
        width = 2 * math.pi * (r + 0.01) / n
        shapes.append(Shape("box", (BOWL_WALL, width, BOWL_HEIGHT),
                            (r * math.cos(a), r * math.sin(a), BOWL_HEIGHT / 2),
                            (0, slant, a), rgba=color))  # +slant about the slab's tangent: the top leans out
    inertia = Shape("cylinder", (BOWL_RADIUS, BOWL_HEIGHT), (0, 0, BOWL_HEIGHT / 3))
    return _single("bowl", 0.12, shapes, inertia, comment="A bowl (r 7 cm, h 5 cm), origin at its base centre; ")


def button_urdf() -> str:
    bx, by, bz = BUTTON_BASE
    parts = ['<?xml version="1.0"?>\n',
             "<!-- A push button: a base (loaded fixed, origin at its bottom centre) and a cap on a prismatic joint "
             "that the world springs back up; generated by sim_bridge/assets_gen.py (edit that, not this). -->\n",
             '<robot name="button">\n']
    parts.append(_link("base", 0.4, [Shape("box", BUTTON_BASE, (0, 0, bz / 2), rgba=(0.2, 0.2, 0.22, 1.0))]))
    parts.append(_joint("button_joint", "prismatic", "base", "cap", xyz=(0, 0, bz), axis=(0, 0, 1),
                        limit=(-BUTTON_TRAVEL, 0.0), effort=5, velocity=0.2, damping=0.5))
    parts.append(_link("cap", 0.02, [Shape("cylinder", BUTTON_CAP, (0, 0, BUTTON_CAP[1] / 2),
                                           rgba=(0.1, 0.7, 0.2, 1.0))]))
    parts.append("</robot>\n")
    return "".join(parts)


#: The cup stand-in of hang_cup: a ring (its handle) of RING_SEGMENTS boxes around a circle of RING_RADIUS
#: (the wire's centre line), the wire RING_WIRE = (radial width, height).
RING_RADIUS, RING_WIRE, RING_SEGMENTS = 0.035, (0.008, 0.02), 16  # 2 cm tall: a broad band to pinch
#: The mug rack: a post on a base plate and one peg from the post's side, tilted up RACK_PEG_TILT towards +y.
RACK_BASE = (0.10, 0.10, 0.012)
RACK_POST = (0.012, 0.20)  # radius, height above the base plate's bottom
RACK_PEG = (0.0065, 0.10)  # radius, length from the post's axis
RACK_PEG_Z = 0.09  # the peg's root (on the post's axis) above the rack's bottom
RACK_PEG_TILT = math.radians(30)


def ring_urdf() -> str:
    rw, rh = RING_WIRE
    seg = 2 * RING_RADIUS * math.tan(math.pi / RING_SEGMENTS) + 0.001  # segments overlap slightly at the joints
    shapes = [Shape("box", (rw, seg, rh), (RING_RADIUS * math.cos(a), RING_RADIUS * math.sin(a), 0), (0, 0, a),
                    rgba=(0.25, 0.45, 0.85, 1.0))
              for a in (2 * math.pi * i / RING_SEGMENTS for i in range(RING_SEGMENTS))]
    inertia = Shape("cylinder", (RING_RADIUS, rh))
    return _single("ring", 0.04, shapes, inertia,
                   comment=f"A ring (the cup's handle; r {RING_RADIUS * 100:g} cm), origin at its centre, "
                           "segment 0 at +x; ")


def rack_urdf() -> str:
    bx, by, bz = RACK_BASE
    r, h = RACK_POST
    pr, pl = RACK_PEG
    t = RACK_PEG_TILT
    wood = (0.45, 0.30, 0.18, 1.0)
    shapes = [Shape("box", RACK_BASE, (0, 0, bz / 2), rgba=wood),
              Shape("cylinder", (r, h - bz), (0, 0, bz + (h - bz) / 2), rgba=wood),
              # the peg's axis: from (0, 0, RACK_PEG_Z) along (0, cos t, sin t)
              Shape("cylinder", (pr, pl), (0, pl / 2 * math.cos(t), RACK_PEG_Z + pl / 2 * math.sin(t)),
                    (-(math.pi / 2 - t), 0, 0), rgba=SILVER)]
    return _single("rack", 0.0, shapes,
                   comment="A mug rack (loaded fixed): post and one peg, origin at its bottom centre; ")


# Folding stand-ins (a towel, a T-shirt): rigid plates on hinges. A plate folds over its hinge onto the part it
# hangs from (the hinge's limit at pi stands in for the contact: PyBullet does not collide a body's own links),
# and carries at its free edge a grip, a small upright tab on a second, parallel hinge (a swivel), so a gripper
# pointing down can hold the tab and carry the edge round a half circle while the tab stays upright. The swivel
# rides on a short slide across the edge (GRIP_SLIDE either way, as cloth gives): with the hinge, the slide and
# the swivel the held tab is free in the plate's plane, so a hand off the exact half circle by a centimetre still
# carries the edge round instead of wrenching the tab out of the fingers.
FOLD_THICKNESS = 0.01
GRIP = (0.02, 0.01, 0.04)  # the tab's x, y (the fingers close along y, the arms' closing direction at yaw 0), z
GRIP_GAP = 0.014  # the swivel's axis beyond the plate's edge (the tab's inner face 4 mm clear of the edge)
GRIP_SLIDE = 0.02  # the swivel's travel along the plate's outward direction, either way from GRIP_GAP
TOWEL = (0.09, 0.14)  # each half: width across the hinge, length along it
TSHIRT_TORSO = (0.16, 0.18)  # x, y
TSHIRT_SLEEVE = (0.07, 0.12)  # width across the hinge (y), length along it (x)
CLOTH = (0.30, 0.55, 0.75, 1.0)
SHIRT = (0.85, 0.35, 0.25, 1.0)


def _point_link(name: str, mass: float) -> str:
    """A link with a small mass and no geometry (the carriage of a slide)."""
    i = mass * 2e-4
    return (f'  <link name="{name}">\n    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{_f(mass)}"/>'
            f'<inertia ixx="{i:.3e}" ixy="0" ixz="0" iyy="{i:.3e}" iyz="0" izz="{i:.3e}"/></inertial>\n  </link>\n')


def _flap(prefix: str, parent: str, hinge_xyz, axis, width: float, length: float, outward, rgba) -> list[str]:
    """Joints and links of a plate hinged on `parent` at `hinge_xyz` (its top edge line) about `axis`, lying
    flat at angle 0 on the `outward` side (a unit vector in the plane, away from the parent), with its swivel
    grip on a slide at the free edge; a positive angle lifts it and folds it back over the hinge."""
    t = FOLD_THICKNESS
    ox, oy = outward
    along_x = abs(ox) < 0.5  # the hinge runs along x
    size = (length, width, t) if along_x else (width, length, t)
    centre = (ox * width / 2, oy * width / 2, -t / 2)
    parts = [_joint(f"{prefix}hinge", "revolute", parent, f"{prefix}flap", xyz=hinge_xyz, axis=axis,
                    limit=(0.0, math.pi), effort=5, velocity=10),
             _link(f"{prefix}flap", 0.05, [Shape("box", size, centre, rgba=rgba)]),
             _joint(f"{prefix}slide", "prismatic", f"{prefix}flap", f"{prefix}carriage",
                    xyz=(ox * (width + GRIP_GAP), oy * (width + GRIP_GAP), -t / 2), axis=(ox, oy, 0),
                    limit=(-GRIP_SLIDE, GRIP_SLIDE), effort=5, velocity=1),
             _point_link(f"{prefix}carriage", 0.02),
             _joint(f"{prefix}swivel", "revolute", f"{prefix}carriage", f"{prefix}grip", axis=axis,
                    limit=(-math.pi - 0.2, 0.2), effort=5, velocity=10),
             _link(f"{prefix}grip", 0.01, [Shape("box", GRIP, (0, 0, GRIP[2] / 2), rgba=DARK)])]
    return parts


def towel_urdf() -> str:
    """The towel: a fixed half, origin at the middle of its hinge edge on the table, lying on +x; the flap on
    -x, folding away from the arms (+x) about the hinge along y."""
    w, length = TOWEL
    t = FOLD_THICKNESS
    parts = ['<?xml version="1.0"?>\n',
             "<!-- A towel stand-in: two plates on a hinge along y, a swivel grip on the free edge; the base half "
             "is loaded fixed, origin at the middle of the hinge edge on the table; generated by "
             "sim_bridge/assets_gen.py (edit that, not this). -->\n", '<robot name="towel">\n',
             _link("base", 0.0, [Shape("box", (w, length, t), (w / 2, 0, t / 2), rgba=CLOTH)])]
    parts += _flap("", "base", (0, 0, t), (0, 1, 0), w, length, (-1, 0), CLOTH)
    parts.append("</robot>\n")
    return "".join(parts)


def tshirt_urdf() -> str:
    """The T-shirt: a fixed torso, origin at its bottom centre, and two sleeves hinged along x on its +y (left)
    and -y (right) edges, each folding inwards over the torso."""
    tx, ty = TSHIRT_TORSO
    w, length = TSHIRT_SLEEVE
    t = FOLD_THICKNESS
    parts = ['<?xml version="1.0"?>\n',
             "<!-- A T-shirt stand-in: a torso plate (loaded fixed, origin at its bottom centre) and two sleeve plates "
             "hinged along x on its sides, each with a swivel grip; generated by sim_bridge/assets_gen.py (edit "
             "that, not this). -->\n", '<robot name="tshirt">\n',
             _link("torso", 0.0, [Shape("box", (tx, ty, t), (0, 0, t / 2), rgba=SHIRT)])]
    parts += _flap("left_", "torso", (0, ty / 2, t), (1, 0, 0), w, length, (0, 1), SHIRT)
    parts += _flap("right_", "torso", (0, -ty / 2, t), (-1, 0, 0), w, length, (0, -1), SHIRT)
    parts.append("</robot>\n")
    return "".join(parts)


APPLE_RADIUS, ORANGE_RADIUS = 0.026, 0.028


def _fruit(name: str, radius: float, mass: float, rgba) -> str:
    """A sphere, origin at its centre, with a little rolling friction so it settles where it lands."""
    text = _single(name, mass, [Shape("sphere", (radius,), rgba=rgba)],
                   comment=f"A fruit stand-in (sphere r {radius * 100:g} cm), origin at its centre; ")
    contact = '    <contact><rolling_friction value="0.002"/><spinning_friction value="0.002"/></contact>\n'
    return text.replace("  </link>\n", contact + "  </link>\n", 1)


def apple_urdf() -> str:
    return _fruit("apple", APPLE_RADIUS, 0.08, (0.80, 0.10, 0.10, 1.0))


def orange_urdf() -> str:
    return _fruit("orange", ORANGE_RADIUS, 0.09, (0.95, 0.55, 0.10, 1.0))


BREAD = (0.02, 0.06, 0.06)  # a slice standing: thickness (x), width (y), height
TOASTER = (0.10, 0.16, 0.09)  # outer x, y, z
TOASTER_SLOT = (0.04, 0.09, 0.02)  # the slot's x, y (1 cm clear of the slice a side), its floor above the bottom
TOASTER_LEVER = (0.04, 0.045, 0.015)  # the knob's x, y, z; it sticks out of the -y face, wide enough to press blind
LEVER_TOP_Z = 0.075  # the knob's centre above the bottom when up
LEVER_TRAVEL = 0.035


def bread_urdf() -> str:
    return _single("bread", 0.03, [Shape("box", BREAD, rgba=(0.85, 0.65, 0.35, 1.0))],
                   comment="A slice of bread (2 x 6 x 6 cm), origin at its centre; ")


def toaster_urdf() -> str:
    """A toaster (loaded fixed, origin at its bottom centre): a slot along y open at the top, and a lever knob on
    the -y face on a prismatic joint, pushed down LEVER_TRAVEL (the world gives it friction, so it stays down)."""
    tx, ty, tz = TOASTER
    sx, sy, floor = TOASTER_SLOT
    metal = (0.72, 0.74, 0.78, 1.0)
    wall_x = (tx - sx) / 2
    end_y = (ty - sy) / 2
    shapes = [Shape("box", (tx, ty, floor), (0, 0, floor / 2), rgba=metal)]
    for side in (-1, 1):
        shapes.append(Shape("box", (wall_x, ty, tz - floor), (side * (sx / 2 + wall_x / 2), 0, (tz + floor) / 2),
                            rgba=metal))
        shapes.append(Shape("box", (sx, end_y, tz - floor), (0, side * (sy / 2 + end_y / 2), (tz + floor) / 2),
                            rgba=metal))
    parts = ['<?xml version="1.0"?>\n',
             "<!-- A toaster: a slot along y open at the top and a lever knob on a prismatic joint on the -y face; "
             "loaded fixed, origin at its bottom centre; generated by sim_bridge/assets_gen.py (edit that, not "
             "this). -->\n", '<robot name="toaster">\n', _link("base", 0.0, shapes)]
    lx, ly, lz = TOASTER_LEVER
    parts.append(_joint("lever_joint", "prismatic", "base", "lever", xyz=(0, -(ty / 2 + ly / 2), LEVER_TOP_Z),
                        axis=(0, 0, 1), limit=(-LEVER_TRAVEL, 0.0), effort=20, velocity=0.5))
    parts.append(_link("lever", 0.01, [Shape("box", TOASTER_LEVER, rgba=BLACK)]))
    parts.append("</robot>\n")
    return "".join(parts)


BAG = (0.16, 0.13, 0.09)  # outer x, y, z of the bag (an open box)
BAG_WALL = 0.01
BAG_FLAP_T = 0.008
# x, y (the fingers close across it: 2 cm thick, so the closed fingers can sit 1 cm off its middle either way, the
# slack a hand off the flap's circle needs), height above the flap
BAG_FIN = (0.08, 0.02, 0.035)
BAG_OPEN_LIMIT = 1.75  # the flap's hinge stops a little past vertical (rad)


def bag_urdf() -> str:
    """A bag (loaded fixed, origin at its bottom centre): an open box and a flap lid hinged along x on its -y
    top edge, covering the opening towards +y at angle 0 (its hinge's lower limit stands in for resting on the
    walls) and lifting up and over towards -y; a rigid fin stands on the flap's free edge, so a gripper holding
    it turns with the flap."""
    bx, by, bz = BAG
    w = BAG_WALL
    cloth = (0.25, 0.55, 0.35, 1.0)
    shapes = [Shape("box", (bx, by, w), (0, 0, w / 2), rgba=cloth)]
    for side in (-1, 1):
        shapes.append(Shape("box", (bx, w, bz - w), (0, side * (by - w) / 2, (bz + w) / 2), rgba=cloth))
        shapes.append(Shape("box", (w, by - 2 * w, bz - w), (side * (bx - w) / 2, 0, (bz + w) / 2), rgba=cloth))
    fx, fy, fz = BAG_FIN
    parts = ['<?xml version="1.0"?>\n',
             "<!-- A bag: an open box and a hinged flap with a fin on its free edge; loaded fixed, origin at its "
             "bottom centre; generated by sim_bridge/assets_gen.py (edit that, not this). -->\n",
             '<robot name="bag">\n', _link("base", 0.0, shapes),
             _joint("flap_hinge", "revolute", "base", "flap", xyz=(0, -by / 2, bz), axis=(1, 0, 0),
                    limit=(0.0, BAG_OPEN_LIMIT), effort=5, velocity=10),
             _link("flap", 0.05, [Shape("box", (bx, by, BAG_FLAP_T), (0, by / 2, BAG_FLAP_T / 2), rgba=cloth),
                                  Shape("box", BAG_FIN, (0, by - fy / 2, BAG_FLAP_T + fz / 2), rgba=DARK)]),
             "</robot>\n"]
    return "".join(parts)


def generate() -> dict[str, str]:
    """file name -> text of every asset."""
    return {
        "piper_x.urdf": piper_x_urdf(),
        "table.urdf": table_urdf(),
        "floor.urdf": floor_urdf(),
        "cube.urdf": cube_urdf(),
        "cola.urdf": cola_urdf(),
        "bowl.urdf": bowl_urdf(),
        "button.urdf": button_urdf(),
        "ring.urdf": ring_urdf(),
        "rack.urdf": rack_urdf(),
        "towel.urdf": towel_urdf(),
        "tshirt.urdf": tshirt_urdf(),
        "apple.urdf": apple_urdf(),
        "orange.urdf": orange_urdf(),
        "bread.urdf": bread_urdf(),
        "toaster.urdf": toaster_urdf(),
        "bag.urdf": bag_urdf(),
    }


def write_all(folder: Path = ASSETS_DIR) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in generate().items():
        path = folder / name
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


if __name__ == "__main__":
    for p in write_all():
        print(p)
