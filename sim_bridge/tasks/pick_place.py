"""Tasks that grasp, carry and place: place_cola, hang_cup, stack_bowls, place_fruits, cook_bread and
pack_bag."""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from ..assets_gen import (APPLE_RADIUS, BAG, BAG_FIN, BAG_FLAP_T, BAG_WALL, BOWL_FLOOR_R, BOWL_HEIGHT, BOWL_WALL, BREAD,
                          COLA, CUBE, LEVER_TOP_Z, LEVER_TRAVEL, ORANGE_RADIUS, RACK_PEG, RACK_PEG_TILT, RACK_PEG_Z,
                          RACK_POST, RING_RADIUS, RING_SEGMENTS, RING_WIRE, TOASTER, TOASTER_LEVER, TOASTER_SLOT)
from ..world import ARMS, BimanualWorld
from .base import _T, TIP_BELOW_TCP, Frame, Move, Pose, Stage, Task, _facing, _ready_joints
from .geometry import _axis, _carry_to, _local_to_world, _objects, _rotate, _wrap, _yaw_of


class PlaceCola(Task):
    """Bimanual: the right arm pushes the bowl from its side of the table to the middle while the left arm
    picks up the cola; the left arm then places the cola in the bowl, releases it, and both arms retreat."""

    name, scene, single_arm = "place_cola", "place_cola", False
    horizon = 360  # 12 s
    description = "right arm pushes the bowl to the middle, left arm picks the cola and places it in the bowl"
    BOWL_GOAL_Y = 0.0
    PUSH_Z = 0.03  # tcp height above the table while pushing (fingertips 1.5 cm up)
    PUSH_GAP = 0.072  # tcp behind the bowl's centre at contact (outer wall + half the closed fingers)
    GRASP_Z = 0.075  # tcp height above the table at the grasp: fingertips at mid-can, gripper body clear of the top
    CARRY_Z = 0.20
    PLACE_Z = 0.087  # bowl floor (1 cm) + the can's grasp offset + 2 mm
    CLEAR_Z = 0.25  # tcp height above the table after letting go (> 5 cm above the can's top)
    HOLD = 0.02  # gripper target while holding the 4.8 cm can (squeezes it)

    def _plan(self, world):
        objects = world.object_poses()
        bowl = objects["bowl"][0]
        bx, by = float(bowl[0]), float(bowl[1])
        push_yaw = _facing("right", (bx, by))
        start = np.array([bx, by - self.PUSH_GAP - 0.03, _T + self.PUSH_Z])
        end = np.array([bx, self.BOWL_GOAL_Y - self.PUSH_GAP, _T + self.PUSH_Z])
        right = [Move(1.5, (start + [0, 0, 0.07], push_yaw, 0.0)), Move(0.8, (start, push_yaw, 0.0)),
                 Move(3.0, (end, push_yaw, 0.0)), Move(0.5, (end + [0, -0.02, 0.09], push_yaw, 0.0)),
                 Move(1.5, joints=_ready_joints())]
        def cola_at(z: float, gripper: float) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:  # where the can is when the segment starts
                x, y = w.object_poses()["cola"][0][:2]
                return (np.array([x, y, _T + z]), _facing("left", (x, y)), gripper)
            return goal

        def bowl_at(z: float) -> Callable[[BimanualWorld], Pose]:
            """The can's centre over the bowl's with its bottom z above the table, the can carried from where
            it sits in the fingers when the segment starts."""
            def goal(w: BimanualWorld) -> Pose:
                x, y = w.object_poses()["bowl"][0][:2]
                yaw = _facing("left", (x, y))
                return _carry_to("left", "cola", lambda _: (x, y, _T + z + COLA[1] / 2), yaw, self.HOLD)(w)
            return goal

        def opened(w: BimanualWorld) -> Pose:
            pos, yaw, _, _ = self._scripts["left"].pose
            return (pos, yaw, 0.07)

        def lifted(w: BimanualWorld) -> Pose:
            pos, yaw, _, _ = self._scripts["left"].pose
            return (np.array([pos[0], pos[1], _T + self.CLEAR_Z]), yaw, 0.07)

        ready_tcp = world.link_pose("left", "tcp")[0]
        left = [Move(0.6, (ready_tcp + [0, 0, _T + self.CARRY_Z - ready_tcp[2]], 0.0, 0.07)),  # up, clear of the can
                Move(1.0, goal=cola_at(self.CARRY_Z, 0.07)), Move(1.0, goal=cola_at(self.GRASP_Z, 0.07)),
                Move(0.3), Move(0.6, goal=cola_at(self.GRASP_Z, self.HOLD)),
                Move(1.0, goal=cola_at(self.CARRY_Z, self.HOLD)), Move(1.3),
                Move(1.5, goal=bowl_at(self.CARRY_Z - self.GRASP_Z)),
                Move(1.2, goal=bowl_at(self.PLACE_Z - self.GRASP_Z)), Move(0.3),
                Move(0.5, goal=opened), Move(0.7, goal=lifted), Move(1.5, joints=_ready_joints())]
        return {"left": left, "right": right}

    def stages(self):
        half_h = COLA[1] / 2

        def cola(f: Frame) -> tuple[np.ndarray, float]:
            pos, orn = f.objects["cola"]
            x, y, z, w = orn
            up_z = 1 - 2 * (x * x + y * y)  # world z of the can's axis
            return pos, math.degrees(math.acos(max(-1.0, min(1.0, up_z))))

        def in_bowl(f: Frame) -> bool:
            (pos, tilt), bowl = cola(f), f.objects["bowl"][0]
            return (np.hypot(*(pos[:2] - bowl[:2])) < 0.03 and tilt < 15
                    and pos[2] - half_h < _T + 0.03)

        def bowl_moved(f: Frame) -> bool:
            return abs(f.objects["bowl"][0][1] - self.BOWL_GOAL_Y) < 0.08

        def lifted(f: Frame) -> bool:
            pos, _ = cola(f)
            return pos[2] - half_h > _T + 0.03 and np.hypot(*(f.tcp["left"][:2] - pos[:2])) < 0.03

        def released(f: Frame) -> bool:
            pos, _ = cola(f)
            return in_bowl(f) and f.gripper("left") > 0.06 and f.tcp["left"][2] > pos[2] + half_h + 0.05

        return (Stage("bowl_to_middle", 15, bowl_moved, "bowl pushed to within 8 cm of the table's midline"),
                Stage("grasp_lift", 25, lifted, "cola lifted > 3 cm off the table in the left gripper"),
                Stage("in_bowl", 40, in_bowl, "cola upright (< 15 deg) resting in the bowl (< 3 cm off-centre)"),
                Stage("release", 20, released, "still in the bowl, left gripper open, tcp > 5 cm above the can"))


class HangCup(Task):
    """Single-arm: the right arm pinches the cup's ring (its handle) at the rim, lifts it, rolls the forearm
    60 deg so the ring stands square to the rack's upward-tilted peg (held at its bottom, the ring above the
    fingers), threads it onto the peg, lets it drop onto the peg and backs off along the peg."""

    name, scene, single_arm = "hang_cup", "hang_cup", True
    horizon = 300  # 10 s
    description = "right arm lifts the cup by its ring handle, rolls it 60 deg and hangs it on the rack's peg"
    GRASP_Z = TIP_BELOW_TCP + 0.005  # tcp above the table at the grasp: fingertips 5 mm up, across the wire
    ROLL = math.pi / 2 - RACK_PEG_TILT  # the ring's axis then lies along the peg (+60 deg: fingers to +y)
    ON_PEG = 0.075  # where along the peg (from the post's axis) the ring is threaded to
    PAST_CENTRE = 0.05  # the peg passes this far above the grasp point (the ring's centre: 0.035, top: 0.066)

    def _peg(self, frame_or_world) -> tuple[np.ndarray, np.ndarray]:
        """(root on the post's axis, unit direction) of the peg, in the world."""
        pos, orn = _objects(frame_or_world)["rack"]
        yaw = _yaw_of(orn)
        t = RACK_PEG_TILT
        d = np.array([-math.sin(yaw) * math.cos(t), math.cos(yaw) * math.cos(t), math.sin(t)])  # rack's +y, up
        return np.asarray(pos) + [0, 0, RACK_PEG_Z], d

    def _plan(self, world):
        objects = world.object_poses()
        centre, orn = objects["cup"]
        ring_yaw = _yaw_of(orn)
        # the segment (a flat face to pinch) nearest the ring's -y side
        step = 2 * math.pi / RING_SEGMENTS
        k = round(_wrap(-math.pi / 2 - ring_yaw) / step)
        a = ring_yaw + k * step
        rim = np.array([centre[0] + RING_RADIUS * math.cos(a), centre[1] + RING_RADIUS * math.sin(a),
                        _T + self.GRASP_Z])
        yaw = _wrap(a + math.pi / 2)  # fingers close along the ring's radius there
        root, d = self._peg(world)
        r = self.ROLL
        # carried at yaw 0, the ring's centre is +y of the grasp point; rolled by r about x it is at
        # R * (0, cos r, sin r) from it (above), and the ring's axis lies along the peg
        towards = np.array([0.0, math.cos(r), math.sin(r)])
        # the ring's centre this far short of the peg (the peg passes PAST_CENTRE beyond the grasp point); the
        # tcp goes where the ring, as it sits in the fingers when the segment starts, needs it
        hang_c = root + self.ON_PEG * d - (self.PAST_CENTRE - RING_RADIUS) * towards
        before = _carry_to("right", "cup", lambda w: hang_c + 0.06 * d, 0.0, 0.0, r)
        hang = _carry_to("right", "cup", lambda w: hang_c, 0.0, 0.0, r)

        def then(offset: Sequence[float], grip: float, roll: float) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:
                pos, _, _, _ = self._scripts["right"].pose
                return (pos + np.asarray(offset, dtype=np.float64), 0.0, grip, roll)
            return goal

        g_open, g_closed = 0.045, 0.0
        lift = rim + [0, 0, 0.10]
        return {"right": [
            Move(1.2, (rim + [0, 0, 0.06], yaw, g_open)), Move(0.8, (rim, yaw, g_open)), Move(0.2),
            Move(0.6, (rim, yaw, g_closed)), Move(0.2),
            Move(1.0, (lift, 0.0, g_closed)),
            Move(1.5, goal=before), Move(0.3),
            Move(1.0, goal=hang), Move(0.2),
            Move(0.5, goal=then((0, 0, 0), 0.05, r)), Move(0.3),
            Move(0.8, goal=then(0.07 * d, 0.05, r)),
            Move(0.6, goal=then((0, -0.03, 0.05), 0.05, 0.0)),
            Move(1.2, joints=_ready_joints())]}

    def stages(self):
        def ring(f: Frame) -> tuple[np.ndarray, np.ndarray]:
            pos, orn = f.objects["cup"]
            return np.asarray(pos), _axis(orn, 2)

        def lifted(f: Frame) -> bool:
            c, _ = ring(f)
            return c[2] > _T + RING_WIRE[1] / 2 + 0.03 and np.linalg.norm(f.tcp["right"] - c) < RING_RADIUS + 0.02

        def threaded(f: Frame) -> bool:
            """The peg's axis passes through the ring's hole, between the post and the peg's tip."""
            c, n = ring(f)
            root, d = self._peg(f)
            dn = float(d @ n)
            if abs(dn) < 0.2:
                return False
            t = float((c - root) @ n) / dn
            x = root + t * d
            return RACK_POST[0] < t < RACK_PEG[1] and np.linalg.norm(x - c) < RING_RADIUS

        def hung(f: Frame) -> bool:
            c, _ = ring(f)
            return (threaded(f) and f.gripper("right") > 0.02 and c[2] - RING_RADIUS > _T + 0.01
                    and np.linalg.norm(f.tcp["right"] - c) > RING_RADIUS + 0.01)

        def retreated(f: Frame) -> bool:
            return hung(f) and np.linalg.norm(f.tcp["right"] - ring(f)[0]) > 0.10

        return (Stage("grasp_lift", 25, lifted, "ring lifted > 3 cm off the table at the right tcp"),
                Stage("threaded", 25, threaded, "the peg passes through the ring's hole"),
                Stage("hung", 35, hung, "ring on the peg, off the table, gripper open and clear of it"),
                Stage("retreat", 15, retreated, "still hanging, tcp > 10 cm from the ring"))


class StackBowls(Task):
    """Single-arm: the right arm pinches the small bowl's wall (one finger inside, one outside), lifts it over
    the big bowl, lowers it until it is just above the big bowl's rim, lets it drop in and retreats."""

    name, scene, single_arm = "stack_bowls", "stack_bowls", True
    horizon = 240  # 8 s
    description = "right arm picks the small bowl by its wall and stacks it into the big bowl; left stays at ready"
    SCALE = 0.85  # the small bowl's scale in the scene
    TIP_Z = 0.02  # fingertips above the small bowl's base at the grasp (its floor is 8.5 mm thick)
    CARRY = 0.09  # the small bowl's base above the table while carried (the big one is 5 cm tall)
    DROP = 0.04  # its base above the table when let go: 3 cm above the big bowl's floor, fingers above its rim
    LEAN = math.radians(20)  # the bowls' walls lean out this much

    def _wall_radius(self, h: float) -> float:
        """Radius of the small bowl's wall centre line at height h above its base (scaled, the slabs lean 20 deg)."""
        slant = math.radians(20)
        rc = BOWL_FLOOR_R + BOWL_HEIGHT / 2 * math.sin(slant) + BOWL_WALL / 2
        return self.SCALE * rc + (h - self.SCALE * BOWL_HEIGHT / 2) * math.tan(slant)

    def _plan(self, world):
        objects = world.object_poses()
        (a, orn_a), (b, _) = objects["bowl_a"], objects["bowl_b"]
        bowl_yaw = _yaw_of(orn_a)
        facing = _facing("right", a[:2])
        step = 2 * math.pi / 12  # the bowl's 12 wall slabs: pinch the one on the bowl's right, seen from the arm
        k = round(_wrap(facing - math.pi / 2 - bowl_yaw) / step)
        ang = bowl_yaw + k * step
        yaw = _wrap(ang + math.pi / 2)
        # the fingers tip inwards by the wall's lean (a roll about the wall's tangent), so the pads lie flat on
        # the slab and hold the bowl level instead of letting it swing about the pinch
        roll = self.LEAN
        z0 = self.TIP_Z + TIP_BELOW_TCP * math.cos(roll)  # tcp above the bowl's base at the grasp
        offset = self._wall_radius(z0) * np.array([math.cos(ang), math.sin(ang), 0.0])
        grasp = np.array([a[0], a[1], _T]) + offset + [0, 0, z0]
        # let go and back off along the wall's lean (the fingers' axis), so the inner finger does not drag it
        back = 0.06 * np.array([math.sin(roll) * math.cos(ang), math.sin(roll) * math.sin(ang), math.cos(roll)])
        # the small bowl (its reported centre of mass), not the tcp, is carried over the big one and lowered
        # into it, from where it sits in the fingers when each segment starts
        com = float(a[2]) - _T  # its centre of mass above its base
        over = _carry_to("right", "bowl_a", lambda w: (b[0], b[1], _T + self.CARRY + com), yaw, 0.0, roll)
        drop = _carry_to("right", "bowl_a", lambda w: (b[0], b[1], _T + self.DROP + com), yaw, 0.0, roll)

        def then(offset: Sequence[float], grip: float, roll_: float) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:
                return (self._scripts["right"].pose[0] + np.asarray(offset, dtype=np.float64), yaw, grip, roll_)
            return goal

        g = 0.045  # open across the 7 mm wall: 1.9 cm clear a side (wider, the inner finger meets the floor)
        return {"right": [
            Move(1.2, (grasp + [0, 0, 0.06], yaw, g, roll)), Move(0.8, (grasp, yaw, g, roll)), Move(0.2),
            Move(0.6, (grasp, yaw, 0.0, roll)), Move(0.2),
            Move(0.8, (grasp + [0, 0, self.CARRY + 0.01], yaw, 0.0, roll)),
            Move(1.2, goal=over), Move(0.8, goal=drop), Move(0.2),
            Move(0.5, goal=then((0, 0, 0), 0.05, roll)), Move(0.5, goal=then(back, 0.05, roll)),
            Move(0.3, goal=then((0, 0, 0.03), 0.05, 0.0)),
            Move(1.2, joints=_ready_joints())]}

    def stages(self):
        def bowls(f: Frame) -> tuple[np.ndarray, np.ndarray, float]:
            (a, orn), (b, _) = f.objects["bowl_a"], f.objects["bowl_b"]
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(_axis(orn, 2)[2])))))
            return np.asarray(a), np.asarray(b), tilt

        def lifted(f: Frame) -> bool:  # level-ish: a bowl tipped onto its side by a finger raises its centre too
            a, _, tilt = bowls(f)
            return a[2] > _T + 0.03 and np.linalg.norm(f.tcp["right"] - a) < 0.09 and tilt < 30

        def above(f: Frame) -> bool:
            a, b, _ = bowls(f)
            return np.hypot(*(a[:2] - b[:2])) < 0.025 and a[2] > b[2] + 0.03

        def stacked(f: Frame) -> bool:
            a, b, tilt = bowls(f)
            return np.hypot(*(a[:2] - b[:2])) < 0.02 and b[2] + 0.004 < a[2] < b[2] + 0.03 and tilt < 20

        def released(f: Frame) -> bool:
            a, _, _ = bowls(f)
            return stacked(f) and f.gripper("right") > 0.03 and f.tcp["right"][2] > a[2] + 0.08

        return (Stage("grasp_lift", 25, lifted,
                      "small bowl lifted > 3 cm off the table at the right tcp, tilted < 30 deg"),
                Stage("above", 20, above, "small bowl carried over the big one (< 2.5 cm off-centre)"),
                Stage("stacked", 40, stacked,
                      "small bowl resting in the big one, upright (< 20 deg), < 2 cm off-centre"),
                Stage("release", 15, released, "still stacked, gripper open, tcp > 8 cm above the small bowl's base"))


class PlaceFruits(Task):
    """Bimanual: each arm picks the fruit in front of it; the right puts the orange in the basket's -y half and
    backs off, then the left puts the apple in the +y half; both return to READY_POSE."""

    name, scene, single_arm = "place_fruits", "place_fruits", False
    horizon = 330  # 11 s
    description = "both arms pick a fruit each and place them in the basket, right then left"
    BASKET_SCALE = 1.3
    RIM = BOWL_HEIGHT * 1.3  # the basket's rim above the table
    OFFSET = 0.035  # each fruit's drop point from the basket's centre, towards its arm

    def _plan(self, world):
        def fruit_at(name: str, arm: str, dz: float, grip: float) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:
                c = w.object_poses()[name][0]
                return (np.array([c[0], c[1], c[2] + dz]), _facing(arm, c[:2]), grip)
            return goal

        def basket_at(arm: str, radius: float, grip: float, dz: float = 0.0) -> Callable[[BimanualWorld], Pose]:
            side = 1.0 if arm == "left" else -1.0

            def goal(w: BimanualWorld) -> Pose:
                b = w.object_poses()["basket"][0]
                xy = np.array([b[0], b[1] + side * self.OFFSET])
                # the fruit's centre above the rim by 1.5 cm + the fingertips' drop below the centre
                return (np.array([xy[0], xy[1], _T + self.RIM + radius + 0.01 + dz]), _facing(arm, xy), grip)
            return goal

        def script(arm: str, fruit: str, radius: float, wait: float) -> list[Move]:
            hold = 0.02
            return [Move(1.2, goal=fruit_at(fruit, arm, 0.07, 0.07)),
                    Move(0.8, goal=fruit_at(fruit, arm, 0.0, 0.07)), Move(0.2),
                    Move(0.6, goal=fruit_at(fruit, arm, 0.0, hold)), Move(0.2),
                    Move(0.8, goal=fruit_at(fruit, arm, 0.12, hold)), Move(wait),
                    Move(1.4, goal=basket_at(arm, radius, hold, 0.03)), Move(0.6, goal=basket_at(arm, radius, hold)),
                    Move(0.2), Move(0.4, goal=basket_at(arm, radius, 0.06)),
                    Move(0.6, goal=basket_at(arm, radius, 0.06, 0.08)), Move(1.2, joints=_ready_joints())]

        return {"right": script("right", "orange", ORANGE_RADIUS, 0.1),
                "left": script("left", "apple", APPLE_RADIUS, 2.6)}

    def stages(self):
        fruits = (("orange", ORANGE_RADIUS, "right"), ("apple", APPLE_RADIUS, "left"))

        def lifted(f: Frame) -> bool:
            return all(f.objects[n][0][2] > _T + r + 0.03 for n, r, _ in fruits)

        def inside(f: Frame, name: str, radius: float) -> bool:
            c, b = f.objects[name][0], f.objects["basket"][0]
            return np.hypot(*(c[:2] - b[:2])) < 0.065 and c[2] - radius < b[2] + 0.03

        def clear(f: Frame) -> bool:
            return all(inside(f, n, r) and f.gripper(arm) > 0.05 and np.linalg.norm(f.tcp[arm] - f.objects[n][0]) > 0.08
                       for n, r, arm in fruits)

        return (Stage("grasp_lift", 20, lifted, "both fruits lifted > 3 cm off the table at once"),
                Stage("orange_in", 30, lambda f: inside(f, "orange", ORANGE_RADIUS),
                      "orange resting in the basket (< 6.5 cm off-centre, < 3 cm over its floor)"),
                Stage("both_in", 30, lambda f: inside(f, "orange", ORANGE_RADIUS) and inside(f, "apple", APPLE_RADIUS),
                      "the apple in the basket too"),
                Stage("release", 20, clear, "both in, both grippers open, each tcp > 8 cm from its fruit"))


class CookBread(Task):
    """Bimanual: the left arm, its wrist turned a quarter turn, pinches the standing slice across its faces at
    its centre, carries it over the toaster, turns it along the slot, lowers its bottom into the slot and lets
    it drop in; then the right arm pushes the toaster's lever down with closed fingers; both return to READY_POSE."""

    name, scene, single_arm = "cook_bread", "cook_bread", False
    horizon = 330  # 11 s
    description = "left arm drops the bread slice into the toaster's slot, then the right arm pushes the lever down"
    HOLD = BREAD[2] / 2  # the tcp at the slice's centre: pinched through its centre of mass, it does not swing
    CLEAR = 0.02  # the slice's bottom above the toaster's top while carried
    INTO = 0.012  # the slice's bottom this far into the slot when let go (the fingertips 3 mm above the top)
    LEVER_DOWN = 0.025  # counts as pressed (travel 0.035)
    PRESS_OUT = 0.028  # where the fingers press the knob: this far out from the toaster's -y face (knob: 4.5 cm)

    def _plan(self, world):
        objects = world.object_poses()
        bread, b_orn = objects["bread"]
        toaster = objects["toaster"][0]
        half = BREAD[2] / 2
        b_yaw = _yaw_of(b_orn)
        grasp = np.asarray(bread) + [0, 0, half - self.HOLD]
        top = _T + TOASTER[2]
        g_open, g_hold, g_let = 0.05, 0.0, 0.05
        b_yaw = _wrap(b_yaw - math.pi / 2)  # the fingers close across the slice's faces (its local x)
        slot_yaw = -math.pi / 2  # the slot runs along y: the fingers close along x
        over_c = np.array([toaster[0], toaster[1], top + self.CLEAR + half])  # the slice's centre over the slot
        into_c = over_c - [0, 0, self.CLEAR + self.INTO]
        # the slice sits in the pinch wherever the fingers left it (up to 1 cm off along the closing direction):
        # carry the slice, not the tcp, over the slot; the fingertips stay 3 mm above the toaster's top
        tips_clear = top + 0.003 + TIP_BELOW_TCP
        over = _carry_to("left", "bread", lambda w: over_c, slot_yaw, g_hold)
        into = _carry_to("left", "bread", lambda w: into_c, slot_yaw, g_hold, min_z=tips_clear)

        def let(grip: float, dz: float = 0.0) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:
                pos, yaw, _, _ = self._scripts["left"].pose
                return (pos + [0, 0, dz], yaw, grip)
            return goal

        ready_tcp = world.link_pose("left", "tcp")[0]
        lift = grasp + [0, 0, over_c[2] + self.HOLD - half - grasp[2]]
        left = [Move(0.5, (ready_tcp + [0, 0, 0.05], 0.0, g_open)),  # up first: the slice is taller than the fingertips
                Move(1.0, (grasp + [0, 0, 0.05], b_yaw, g_open)), Move(0.7, (grasp, b_yaw, g_open)), Move(0.2),
                Move(0.5, (grasp, b_yaw, g_hold)), Move(0.2),
                Move(0.9, (lift, b_yaw, g_hold)),
                Move(1.3, goal=over), Move(0.7, goal=into), Move(0.2),
                Move(0.4, goal=let(g_let)), Move(0.8, goal=let(g_let, 0.09)),
                Move(1.2, joints=_ready_joints())]
        # the closed fingers press the knob's outer half, 2.8 cm out from the toaster's face (1.4 cm clear of it)
        knob = _local_to_world(toaster, 0.0,
                               (0.0, -(TOASTER[1] / 2 + self.PRESS_OUT), LEVER_TOP_Z + TOASTER_LEVER[2] / 2))
        yaw = _facing("right", knob[:2])
        above = knob + [0, 0, TIP_BELOW_TCP + 0.04]
        press = knob + [0, 0, TIP_BELOW_TCP - LEVER_TRAVEL - 0.002]
        right = [Move(4.6), Move(1.3, (above, yaw, 0.0)), Move(0.3), Move(1.0, (press, yaw, 0.0)), Move(0.3),
                 Move(0.8, (above + [0, 0, 0.03], yaw, 0.0)), Move(1.2, joints=_ready_joints())]
        return {"left": left, "right": right}

    def stages(self):
        def bread(f: Frame) -> tuple[np.ndarray, float]:
            pos, orn = f.objects["bread"]
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(_axis(orn, 2)[2])))))
            return np.asarray(pos), tilt

        def lifted(f: Frame) -> bool:
            c, _ = bread(f)
            return c[2] - BREAD[2] / 2 > _T + 0.03

        def in_slot(f: Frame) -> bool:
            (c, tilt), t = bread(f), f.objects["toaster"][0]
            return (abs(c[0] - t[0]) < 0.015 and abs(c[1] - t[1]) < 0.03 and tilt < 20
                    and c[2] - BREAD[2] / 2 < t[2] + TOASTER_SLOT[2] + 0.01)

        def lever(f: Frame) -> bool:
            return in_slot(f) and f.joints["toaster.lever_joint"] < -self.LEVER_DOWN

        def clear(f: Frame) -> bool:
            c = f.objects["bread"][0]
            return lever(f) and f.gripper("left") > 0.04 and all(np.linalg.norm(f.tcp[a] - c) > 0.10 for a in ARMS)

        return (Stage("grasp_lift", 20, lifted, "slice lifted > 3 cm off the table"),
                Stage("in_slot", 35, in_slot, "slice down in the slot, upright (< 20 deg)"),
                Stage("lever_down", 30, lever,
                      f"lever pushed down >= {self.LEVER_DOWN * 100:g} cm, the slice in the slot"),
                Stage("release", 15, clear,
                      "still in, lever down, left gripper open, both tcps > 10 cm from the slice"))


class PackBag(Task):
    """Bimanual: the right arm takes the fin on the bag's flap and lifts the flap 60 deg about its hinge, the
    wrist rolling with it (the fin is rigid), and holds it there; the left arm picks the item and drops it into
    the uncovered half of the opening; the right arm lowers the flap shut, lets go, and both retreat."""

    name, scene, single_arm = "pack_bag", "pack_bag", False
    horizon = 390  # 13 s
    description = "right arm holds the bag's flap open (wrist rolled 60 deg), left drops the item in, right closes it"
    OPEN = math.radians(60)
    FIN_TCP = 0.02  # the tcp this far above the flap along the fin (the fingertips 5 mm above the flap)
    IS_OPEN = math.radians(45)
    IS_SHUT = 0.1

    def _flap_tcp(self, world_or_frame, theta: float) -> np.ndarray:
        """The right tcp on the fin with the flap at `theta`."""
        pos, orn = _objects(world_or_frame)["bag"]
        yaw = _yaw_of(orn)
        hinge = _local_to_world(pos, yaw, (0.0, -BAG[1] / 2, BAG[2]))
        axis = _local_to_world(np.zeros(3), yaw, (1.0, 0.0, 0.0))
        grip = _local_to_world(np.zeros(3), yaw, (0.0, BAG[1] - BAG_FIN[1] / 2, BAG_FLAP_T + self.FIN_TCP))
        return hinge + _rotate(grip, axis, theta)

    def _plan(self, world):
        objects = world.object_poses()
        yaw = _yaw_of(objects["bag"][1])

        def flap_path(theta0: float, theta1: float) -> Callable[[BimanualWorld], Callable[[float], Pose]]:
            def make(w: BimanualWorld) -> Callable[[float], Pose]:
                def at(s_: float) -> Pose:
                    theta = theta0 + s_ * (theta1 - theta0)
                    return (self._flap_tcp(w, theta), yaw, 0.0, theta)
                return at
            return make

        fin = self._flap_tcp(world, 0.0)
        ready_r = world.link_pose("right", "tcp")[0]
        g_fin = 0.05  # open across the 2 cm fin: 1.5 cm clear a side
        right = [Move(0.6, (ready_r + [0, 0, fin[2] + 0.05 - ready_r[2]], 0.0, g_fin)),
                 Move(1.0, (fin + [0, 0, 0.05], yaw, g_fin)), Move(0.6, (fin, yaw, g_fin)), Move(0.2),
                 Move(0.5, (fin, yaw, 0.0)), Move(0.2),
                 Move(2.0, path=flap_path(0.0, self.OPEN)),  # ends at 5.1 s
                 Move(3.1),  # holds while the left arm drops the item in and lifts off
                 Move(2.0, path=flap_path(self.OPEN, 0.0)), Move(0.2),
                 Move(0.4, (fin, yaw, g_fin)), Move(0.6, (fin + [0, 0, 0.06], yaw, g_fin)),
                 Move(1.2, joints=_ready_joints())]

        item, i_orn = objects["item"]
        facing = _facing("left", item[:2])
        quarter = math.pi / 2  # the cube can be pinched on any pair of faces: take the one nearest facing - 90 deg
        i_yaw = _yaw_of(i_orn)
        g_yaw = i_yaw + quarter * round(_wrap(facing - quarter - i_yaw) / quarter)
        bag = objects["bag"][0]
        drop_xy = _local_to_world(bag, yaw, (0.0, BAG[1] / 4, 0.0))[:2]  # the middle of the uncovered half
        drop = np.array([drop_xy[0], drop_xy[1], _T + BAG[2] + 0.01 + CUBE / 2])
        ready_l = world.link_pose("left", "tcp")[0]
        left = [Move(0.5, (ready_l + [0, 0, 0.04], 0.0, 0.07)),
                Move(1.0, (np.asarray(item) + [0, 0, 0.06], g_yaw, 0.07)), Move(0.7, (np.asarray(item), g_yaw, 0.07)),
                Move(0.2), Move(0.5, (np.asarray(item), g_yaw, 0.0)), Move(0.2),
                Move(0.8, (np.asarray(item) + [0, 0, 0.12], g_yaw, 0.0)), Move(1.2),  # ready at 5.1 s
                Move(1.3, (drop + [0, 0, 0.05], -quarter, 0.0)), Move(0.6, (drop, -quarter, 0.0)), Move(0.1),
                # let go wide open: a cube turned in the fingers wedges them 5.5 cm apart
                Move(0.4, (drop, -quarter, 0.07)), Move(0.6, (drop + [0, 0, 0.08], -quarter, 0.07)),
                Move(1.2, joints=_ready_joints())]
        return {"left": left, "right": right}

    def stages(self):
        def flap(f: Frame) -> float:
            return f.joints["bag.flap_hinge"]

        def opened(f: Frame) -> bool:
            return flap(f) > self.IS_OPEN

        def in_bag(f: Frame) -> bool:
            (c, _), (b, orn) = f.objects["item"], f.objects["bag"]
            d = np.asarray(c) - b
            yaw = _yaw_of(orn)
            lx = math.cos(yaw) * d[0] + math.sin(yaw) * d[1]
            ly = -math.sin(yaw) * d[0] + math.cos(yaw) * d[1]
            inner = (BAG[0] / 2 - BAG_WALL, BAG[1] / 2 - BAG_WALL)
            return abs(lx) < inner[0] and abs(ly) < inner[1] and d[2] < BAG[2] - CUBE / 2

        def shut(f: Frame) -> bool:
            return in_bag(f) and flap(f) < self.IS_SHUT

        def clear(f: Frame) -> bool:
            return (shut(f) and f.gripper("right") > 0.03
                    and np.linalg.norm(f.tcp["right"] - self._flap_tcp(f, flap(f))) > 0.05)

        return (Stage("open", 20, opened, "flap lifted > 45 deg by its fin"),
                Stage("in_bag", 35, in_bag, "item inside the bag, below its rim"),
                Stage("closed", 30, shut, "flap lowered shut (< 6 deg) over the item"),
                Stage("release", 15, clear, "still shut, right gripper open and > 5 cm from the fin"))
