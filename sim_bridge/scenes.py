"""Scenes: which task objects stand on the table and where they may be placed (no pybullet, no rclpy).

World frame: z up, the floor at z = 0, the table top at z = TABLE_HEIGHT; the two arms stand near the back edge
of the table at x = 0, `left` at y = +0.3 and `right` at y = -0.3, both facing +x (the workspace). A scene
object's region is where its centre may be placed (world x, y); `reset(seed, scene)` draws every object's
(x, y, yaw) from a numpy Generator seeded with the seed, rejecting overlaps, so the same seed gives the same
layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .assets_gen import (APPLE_RADIUS, BAG, BOWL_RADIUS, BREAD, BUTTON_BASE, COLA, CUBE, ORANGE_RADIUS, RACK_BASE,
                         RING_RADIUS, RING_WIRE, TABLE_HEIGHT, TOASTER, TOWEL, TSHIRT_TORSO)
from .errors import SceneError

__all__ = ["SceneObject", "SCENES", "DEFAULT_SCENE", "sample_layout", "observed_objects", "TABLE_HEIGHT"]


@dataclass(frozen=True)
class SceneObject:
    name: str  # unique within the scene; object_poses() uses it
    urdf: str  # file in sim_bridge/assets/
    region: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max (world, m)
    radius: float  # footprint radius (m), for the overlap test
    rest_z: float  # height of the origin above the table top when resting (m), before scaling
    scale: float = 1.0
    fixed: bool = False
    yaw: tuple[float, float] = (-np.pi, np.pi)
    #: Articulated objects: the dry friction (N m, or N for a prismatic joint) of every joint but a button's,
    #: and the links whose world poses `object_poses()` reports after the object's own, as 'name_link'.
    joint_friction: float = 0.0
    parts: tuple[str, ...] = ()


def _cube(name: str, region, scale: float = 1.0) -> SceneObject:
    return SceneObject(name, "cube.urdf", region, 0.75 * CUBE * scale, CUBE / 2, scale, yaw=(-np.pi / 4, np.pi / 4))


def _cola(name: str, region) -> SceneObject:
    return SceneObject(name, "cola.urdf", region, COLA[0], COLA[1] / 2, yaw=(0.0, 0.0))


def _bowl(name: str, region, scale: float = 1.0) -> SceneObject:
    return SceneObject(name, "bowl.urdf", region, (BOWL_RADIUS + 0.01) * scale, 0.0, scale)


def _button(name: str, region) -> SceneObject:
    return SceneObject(name, "button.urdf", region, 0.6 * BUTTON_BASE[0], 0.0, fixed=True, yaw=(-0.3, 0.3))


#: The fold assets (loaded fixed) float this far above the table: a plate flush with the table top touches it
#: whenever its hinge gives a hair, and that contact upsets the hinges' dry friction (the grip tab drifted over).
FOLD_HOVER = 0.001

# Regions: the right arm works at y < 0, the left at y > 0; x 0.22..0.48 is comfortably reachable.
SCENES: dict[str, tuple[SceneObject, ...]] = {
    "empty": (),
    "tabletop": (
        _cube("cube", (0.25, 0.42, -0.40, -0.12)),
        _cola("cola", (0.25, 0.42, 0.12, 0.40)),
        _bowl("bowl", (0.32, 0.45, -0.10, 0.10)),
        _button("button", (0.22, 0.30, -0.45, 0.45)),
    ),
    "press_button": (_button("button", (0.28, 0.42, -0.40, -0.18)),),
    # the 6 cm box stays in front of the right gripper's READY_POSE footprint, whose fingertips hang 5.4 cm up
    "push_box": (_cube("box", (0.24, 0.31, -0.40, -0.22), scale=1.5),),
    "stack_bowls": (
        _bowl("bowl_a", (0.28, 0.42, -0.42, -0.28), scale=0.85),
        _bowl("bowl_b", (0.28, 0.42, -0.18, -0.05)),
    ),
    # the ring lies flat in front of the right arm; the rack stands nearer the midline, its peg (9-14 cm up)
    # pointing -y, back towards the ring (yaw pi)
    "hang_cup": (
        SceneObject("cup", "ring.urdf", (0.27, 0.34, -0.34, -0.27), RING_RADIUS + RING_WIRE[0], RING_WIRE[1] / 2),
        SceneObject("rack", "rack.urdf", (0.33, 0.40, -0.13, -0.10), 0.5 * RACK_BASE[0] * 2 ** 0.5, 0.0,
                    fixed=True, yaw=(np.pi, np.pi)),
    ),
    # the towel's hinge (its origin) in front of the right arm, the flap on the arm's side (-x) with its grip
    "fold_towel": (
        SceneObject("towel", "towel.urdf", (0.33, 0.37, -0.33, -0.27), TOWEL[0] + 0.02, FOLD_HOVER, fixed=True,
                    yaw=(-0.2, 0.2), joint_friction=0.01, parts=("flap",)),
    ),
    # the T-shirt lies across the midline, a sleeve towards each arm
    "fold_tshirt": (
        SceneObject("tshirt", "tshirt.urdf", (0.31, 0.37, -0.03, 0.03), TSHIRT_TORSO[1] / 2, FOLD_HOVER, fixed=True,
                    yaw=(-0.12, 0.12), joint_friction=0.01, parts=("left_flap", "right_flap")),
    ),
    # a fruit in front of each arm (x <= 0.33: clear of the READY_POSE fingertips 5.4 cm up), the basket (the
    # bowl at 1.3: r 9 cm, 6.5 cm tall) on the midline between them
    "place_fruits": (
        SceneObject("apple", "apple.urdf", (0.26, 0.33, 0.18, 0.32), APPLE_RADIUS, APPLE_RADIUS, yaw=(0.0, 0.0)),
        SceneObject("orange", "orange.urdf", (0.26, 0.33, -0.32, -0.18), ORANGE_RADIUS, ORANGE_RADIUS, yaw=(0.0, 0.0)),
        _bowl("basket", (0.38, 0.43, -0.03, 0.03), scale=1.3),
    ),
    # the slice stands in front of the left arm (its width along y), the toaster on the midline, lever to -y
    "cook_bread": (
        SceneObject("bread", "bread.urdf", (0.26, 0.32, 0.18, 0.28), 0.04, BREAD[2] / 2, yaw=(-0.2, 0.2)),
        SceneObject("toaster", "toaster.urdf", (0.38, 0.42, -0.03, 0.03), 0.5 * float(np.hypot(*TOASTER[:2])), 0.0,
                    fixed=True, yaw=(0.0, 0.0), joint_friction=1.0, parts=("lever",)),
    ),
    # the bag right of the midline, its flap's hinge on the right arm's side; the item in front of the left arm
    "pack_bag": (
        SceneObject("bag", "bag.urdf", (0.34, 0.40, -0.16, -0.12), 0.5 * float(np.hypot(*BAG[:2])), 0.0, fixed=True,
                    yaw=(0.0, 0.0), joint_friction=0.01, parts=("flap",)),
        _cube("item", (0.26, 0.33, 0.15, 0.28)),
    ),
    # the can (12 cm tall) stays in front of the left gripper's READY_POSE footprint (x 0.37..0.41,
    # y 0.255..0.345), which it would otherwise intersect at reset
    "place_cola": (
        _cola("cola", (0.24, 0.32, 0.16, 0.40)),
        _bowl("bowl", (0.28, 0.40, -0.38, -0.15)),
    ),
}
# pretraining (sim_bridge.pretraining): a block in front of each arm, none of the benchmark's objects
SCENES["pretrain_blocks"] = (_cube("block_r", (0.26, 0.40, -0.36, -0.16)), _cube("block_l", (0.26, 0.40, 0.16, 0.36)))
DEFAULT_SCENE = "tabletop"


def observed_objects(scene: str) -> list[str]:
    """The names `BimanualWorld.object_poses()` (and so `Frame.objects`) reports for `scene`, in its order: each
    object, followed by its parts as 'object_link' (a hinged plate, a lever); at most four in every scene."""
    if scene not in SCENES:
        raise SceneError(f"unknown scene {scene!r}; known scenes: {sorted(SCENES)}")
    return [n for o in SCENES[scene] for n in (o.name, *(f"{o.name}_{part}" for part in o.parts))]


def sample_layout(scene: str, seed: int, max_tries: int = 200) -> list[tuple[SceneObject, np.ndarray]]:
    """[(object, [x, y, z, yaw])] for `scene`, a pure function of (scene, seed)."""
    if scene not in SCENES:
        raise SceneError(f"unknown scene {scene!r}; known scenes: {sorted(SCENES)}")
    rng = np.random.default_rng(int(seed))
    placed: list[tuple[SceneObject, np.ndarray]] = []
    for obj in SCENES[scene]:
        x0, x1, y0, y1 = obj.region
        for _ in range(max_tries):
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            yaw = rng.uniform(*obj.yaw) if obj.yaw[0] < obj.yaw[1] else obj.yaw[0]
            if all(np.hypot(x - p[0], y - p[1]) > obj.radius + o.radius + 0.02 for o, p in placed):
                placed.append((obj, np.array([x, y, TABLE_HEIGHT + obj.rest_z * obj.scale, yaw])))
                break
        else:
            raise SceneError(f"scene {scene!r}: no free place for {obj.name!r} after {max_tries} tries (seed {seed})")
    return placed
