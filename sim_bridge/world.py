"""The bimanual PiPER-X world in PyBullet (DIRECT), without ROS: offline tools and the node share it.

Physics runs at a fixed 200 Hz step on a client of its own. Each arm takes 7 targets in the driver's layout,
joint1..joint6 (rad) and the gripper opening (m, the sum of the two fingers); `set_joint_targets` clamps them
to the SDK limits itself (PyBullet's URDF limits are soft) and says how many it clamped. Same seed and same
commands give bitwise identical trajectories: `reset` rebuilds the simulation from nothing, in a fixed order.

Joint positions are reported as the PiPER's encoders report them: whole counts of the SDK's resolution
(0.001 deg for the joints, 1 um for the gripper opening, `ENCODER_RESOLUTION`) with one count of dither either
way, redrawn at every physics step from the reset seed (so a reading is noisy yet the same seed reads the same
noise). Velocities and efforts are the simulator's.

Cameras `front`, `head`, `left_wrist`, `right_wrist` render RGB at a configurable size; the wrist cameras ride
on each arm's `wrist_camera` link. The EGL renderer is used when its plugin loads (Debian: libegl1,
libegl-mesa0, libgl1-mesa-dri), otherwise PyBullet's TINY software renderer; `renderer` says which.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import os
import sys
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np
import pybullet as p

from fan_ros.core.errors import DimensionError, NonFiniteError

from .assets_gen import ASSETS_DIR, TABLE_HEIGHT, TABLE_X
from .errors import RendererError, SimError
from .scenes import DEFAULT_SCENE, SCENES, sample_layout

__all__ = [
    "BimanualWorld", "CameraIntrinsics", "CameraSpec", "CAMERAS", "ARMS", "JOINT_NAMES", "PHYSICS_HZ",
    "STEP_NS", "READY_POSE", "BUTTON_PRESSED_DEPTH", "ENCODER_RESOLUTION", "joint_limits", "egl_available",
]

PHYSICS_HZ = 200
STEP_NS = 1_000_000_000 // PHYSICS_HZ  # 5 ms, exact: sim time is an integer count of steps
ARMS = ("left", "right")
JOINT_NAMES = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "gripper")
ARM_JOINTS = JOINT_NAMES[:6]
FINGERS = ("gripper_finger1", "gripper_finger2")
#: Arm bases on the table top, both facing +x.
ARM_BASES = {"left": (0.0, 0.3, TABLE_HEIGHT), "right": (0.0, -0.3, TABLE_HEIGHT)}
#: The pose both arms are reset to: the gripper about 7 cm above the table, 0.39 m ahead of the base,
#: pointing down, open.
READY_POSE = np.array([0.0, 1.745, -1.134, 0.0, 1.047, 0.0, 0.07])

# Motor settings of PyBullet's position controller (per joint1..6, then each finger).
_FORCE = np.array([60.0, 80.0, 60.0, 20.0, 20.0, 10.0])
_MAX_VELOCITY = np.array([3.0, 3.0, 3.0, 4.0, 4.0, 4.0])
_POSITION_GAIN = 0.2
_FINGER_FORCE = 20.0
_FINGER_MAX_VELOCITY = 0.1
_BUTTON_SPRING_FORCE = 3.0
#: The button counts as pressed when its cap is pushed down this far (m; travel 0.01).
BUTTON_PRESSED_DEPTH = 0.006
#: One encoder count of joint1..6 (rad: the SDK reports joint angles in 0.001 deg) and of the gripper opening
#: (m: the SDK reports it in 0.001 mm).
ENCODER_RESOLUTION = np.array([np.deg2rad(0.001)] * 6 + [1e-6])
#: Half the gripper opening range: the finger positions inverse_kinematics assumes (they do not move the tcp).
FINGER_STROKE_HALF = 0.035 / 2


@functools.lru_cache(maxsize=1)
def joint_limits() -> np.ndarray:
    """(7, 2) [lower, upper] of joint1..6 and the gripper opening: the embodiment's (config/embodiment)."""
    from fan_ros.config import load_embodiment

    emb = load_embodiment()
    if tuple(emb.arm_joint_names) != JOINT_NAMES:
        raise SimError(f"embodiment {emb.name!r} has joints {emb.arm_joint_names}, sim_bridge models {JOINT_NAMES}")
    limits = np.array([emb.joint_limits[name] for name in JOINT_NAMES], dtype=np.float64)
    limits.setflags(write=False)
    return limits


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a rendered image (ROS convention: pixel centres at integer coordinates)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def k(self) -> list[float]:
        return [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]

    @property
    def p(self) -> list[float]:
        return [self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0]


@dataclass(frozen=True)
class CameraSpec:
    """A fixed camera (eye, target) or one riding on an arm's link (arm, link): looks along the link's +x,
    image up along its +z."""

    name: str
    vfov_deg: float
    near: float = 0.01
    far: float = 3.0
    eye: tuple[float, float, float] | None = None
    target: tuple[float, float, float] | None = None
    arm: str | None = None
    link: str = "wrist_camera"

    def intrinsics(self, width: int, height: int) -> CameraIntrinsics:
        fy = (height / 2.0) / np.tan(np.radians(self.vfov_deg) / 2.0)
        return CameraIntrinsics(width, height, float(fy), float(fy), (width - 1) / 2.0, (height - 1) / 2.0)


_T = TABLE_HEIGHT
CAMERAS: dict[str, CameraSpec] = {
    # across the table, looking back at the arms and the workspace
    "front": CameraSpec("front", 50.0, eye=(1.25, 0.0, _T + 0.55), target=(0.3, 0.0, _T)),
    # above and behind the arms (the head camera of a bimanual rig), looking down at the workspace
    "head": CameraSpec("head", 55.0, eye=(-0.3, 0.0, _T + 0.7), target=(0.38, 0.0, _T)),
    "left_wrist": CameraSpec("left_wrist", 65.0, arm="left"),
    "right_wrist": CameraSpec("right_wrist", 65.0, arm="right"),
}


def camera_namespace(camera: str) -> str:
    """The ROS namespace a simulated camera publishes under (cam_head/color/image_raw for "head")."""
    return f"cam_{camera}"


def camera_of_namespace(namespace: str) -> str:
    """The simulated camera behind a namespace (inverse of camera_namespace); an unknown one raises SimError."""
    camera = namespace.removeprefix("cam_")
    if namespace == camera or camera not in CAMERAS:
        raise SimError(f"unknown camera {namespace!r}; the simulator has {sorted(camera_namespace(c) for c in CAMERAS)}")
    return camera


def _flush_c_stdio() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def _quiet(*streams) -> Iterator[None]:
    """Silence the C-level output of `streams` (default stdout) for the duration: the EGL plugin prints its
    device choice and vendor strings when it starts and stops."""
    fds = []
    for stream in streams or (sys.stdout,):
        try:
            stream.flush()
            fds.append(stream.fileno())
        except (AttributeError, OSError, ValueError):
            pass
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "wb") as null:
            for fd in fds:
                os.dup2(null.fileno(), fd)
        yield
    finally:
        _flush_c_stdio()  # what C code buffered while silenced goes to /dev/null, not out later
        for fd, copy in zip(fds, saved):
            os.dup2(copy, fd)
            os.close(copy)


def _egl_plugin_path() -> str | None:
    spec = importlib.util.find_spec("eglRenderer")  # what pkgutil.get_loader('eglRenderer') finds
    return spec.origin if spec is not None and spec.origin else None


def egl_available() -> bool:
    """Whether the EGL plugin loads and renders here (tried on a scratch client)."""
    try:
        world = BimanualWorld(renderer="egl", scene="empty")
    except RendererError:
        return False
    world.close()
    return True


#: At and below this many pixels per frame 'auto' picks TINY: on Mesa llvmpipe it renders four small cameras
#: faster than EGL (bench/sim_bridge.py: 62.5 vs 25.8 sets/s at 96x96, 32.1 vs 17.5 at 160x120; EGL wins at 320x240).
AUTO_TINY_MAX_PIXELS = 160 * 120


class BimanualWorld:
    """Two PiPER-X arms at a table, on a PyBullet DIRECT client of their own."""

    def __init__(self, seed: int = 0, scene: str = DEFAULT_SCENE, *, camera_width: int = 96,
                 camera_height: int = 96, renderer: str = "auto") -> None:
        if renderer not in ("auto", "egl", "tiny"):
            raise RendererError(f"renderer must be 'auto', 'egl' or 'tiny', got {renderer!r}")
        self.camera_width, self.camera_height = int(camera_width), int(camera_height)
        self._cid = p.connect(p.DIRECT)
        if self._cid < 0:
            raise SimError("pybullet.connect(DIRECT) failed")
        self._closed = False
        self._egl_plugin = -1
        #: 'egl' or 'tiny': the renderer in use.
        self.renderer = "tiny"
        #: Why EGL is not in use ('' when it is).
        self.renderer_note = "renderer='tiny' asked for" if renderer == "tiny" else ""
        self._limits = joint_limits()
        self._bodies: dict[str, int] = {}
        self._joint_index: dict[str, dict[str, int]] = {}
        self._link_index: dict[str, dict[str, int]] = {}
        self._targets: dict[str, np.ndarray] = {}
        self._objects: dict[str, int] = {}
        self._parts: dict[str, list[tuple[str, int]]] = {}  # object -> [(reported name, link index)]
        self._object_joints: dict[str, tuple[int, int]] = {}  # 'object.joint' -> (body, joint index)
        self._button_joint: int | None = None
        self._steps = 0
        self._encoder_rng = np.random.default_rng(0)
        self._encoder_dither = {arm: np.zeros(len(JOINT_NAMES)) for arm in ARMS}
        self.scene = scene
        self.seed = int(seed)
        try:
            if renderer == "auto" and self.camera_width * self.camera_height <= AUTO_TINY_MAX_PIXELS:
                self.renderer_note = f"auto: TINY outruns EGL at {self.camera_width}x{self.camera_height}"
            elif renderer in ("auto", "egl"):
                self._try_egl(required=renderer == "egl")
            self.reset(seed, scene)
            if self.renderer == "egl" and not self._egl_renders():
                self._unload_egl("the EGL plugin loaded but produced no image")
                if renderer == "egl":
                    raise RendererError(f"EGL renderer unusable: {self.renderer_note}")
        except BaseException:
            self.close()
            raise

    # -- renderer -----------------------------------------------------------------------------------------
    def _try_egl(self, required: bool) -> None:
        path = _egl_plugin_path()
        if path is None:
            self.renderer_note = "PyBullet's eglRenderer module is not installed"
        else:
            with _quiet(sys.stdout, sys.stderr):
                plugin = p.loadPlugin(path, "_eglRendererPlugin", physicsClientId=self._cid)
            if plugin >= 0:
                self._egl_plugin, self.renderer, self.renderer_note = plugin, "egl", ""
                return
            self.renderer_note = "loadPlugin(eglRenderer) failed (libegl1, libegl-mesa0, libgl1-mesa-dri missing?)"
        if required:
            raise RendererError(f"EGL renderer unavailable: {self.renderer_note}")

    def _unload_egl(self, why: str) -> None:
        with _quiet():
            p.unloadPlugin(self._egl_plugin, physicsClientId=self._cid)
        self._egl_plugin, self.renderer, self.renderer_note = -1, "tiny", why

    def _egl_renders(self) -> bool:
        try:
            image = self.render("front")
        except p.error:  # type: ignore[attr-defined]
            return False
        return bool(image.std() > 0)

    # -- building -------------------------------------------------------------------------------------------
    def _load(self, name: str, pos, orn=(0, 0, 0, 1), fixed: bool = False, scale: float = 1.0) -> int:
        path = ASSETS_DIR / name
        body = p.loadURDF(str(path), basePosition=pos, baseOrientation=orn, useFixedBase=fixed,
                          globalScaling=scale, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self._cid)
        if body < 0:
            raise SimError(f"{path}: pybullet could not load it")
        return body

    def reset(self, seed: int | None = None, scene: str | None = None) -> None:
        """Rebuild the world from nothing: arms at READY_POSE, the scene's objects placed from `seed`."""
        seed = self.seed if seed is None else int(seed)
        scene = self.scene if scene is None else scene
        if scene not in SCENES:
            from .errors import SceneError

            raise SceneError(f"unknown scene {scene!r}; known scenes: {sorted(SCENES)}")
        layout = sample_layout(scene, seed)
        cid = self._cid
        p.resetSimulation(physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=1.0 / PHYSICS_HZ, numSubSteps=0, numSolverIterations=50,
                                    deterministicOverlappingPairs=1, physicsClientId=cid)
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        self._load("floor.urdf", (0, 0, 0), fixed=True)
        self._load("table.urdf", (TABLE_X, 0, TABLE_HEIGHT), fixed=True)
        self._bodies.clear()
        for arm in ARMS:
            body = self._load("piper_x.urdf", ARM_BASES[arm], fixed=True)
            self._bodies[arm] = body
            joints, links = {}, {}
            for j in range(p.getNumJoints(body, physicsClientId=cid)):
                info = p.getJointInfo(body, j, physicsClientId=cid)
                joints[info[1].decode()] = j
                links[info[12].decode()] = j
            self._joint_index[arm], self._link_index[arm] = joints, links
            for finger in ("finger1", "finger2"):
                p.changeDynamics(body, links[finger], lateralFriction=1.5, physicsClientId=cid)
            self._reset_arm(arm, READY_POSE)
        self._objects.clear()
        self._parts.clear()
        self._object_joints.clear()
        self._button_joint = None
        for obj, (x, y, z, yaw) in layout:
            orn = p.getQuaternionFromEuler((0.0, 0.0, float(yaw)))
            body = self._load(obj.urdf, (float(x), float(y), float(z)), orn, fixed=obj.fixed, scale=obj.scale)
            p.changeDynamics(body, -1, lateralFriction=0.8, physicsClientId=cid)
            self._objects[obj.name] = body
            if obj.urdf == "button.urdf":
                self._button_joint = body
                # the cap's spring: a weak position motor holding it up
                p.setJointMotorControl2(body, 0, p.POSITION_CONTROL, targetPosition=0.0,
                                        force=_BUTTON_SPRING_FORCE, positionGain=0.2, physicsClientId=cid)
            self._articulate(obj, body)
        self._steps = 0
        self._encoder_rng = np.random.default_rng([seed, 0xE5C0])
        self._draw_encoder_dither()
        self.seed, self.scene = seed, scene

    def _articulate(self, obj, body: int) -> None:
        """Index an object's movable joints ('object.joint') and the links it reports as parts; joints other
        than the button's get a velocity motor of force `obj.joint_friction` (N m or N) at zero speed: a dry
        friction that keeps a hinge where it was left, instead of PyBullet's default motor that locks it."""
        links = {}
        for j in range(p.getNumJoints(body, physicsClientId=self._cid)):
            info = p.getJointInfo(body, j, physicsClientId=self._cid)
            links[info[12].decode()] = j
            if info[2] == p.JOINT_FIXED:
                continue
            self._object_joints[f"{obj.name}.{info[1].decode()}"] = (body, j)
            if obj.urdf != "button.urdf":
                p.changeDynamics(body, j, lateralFriction=0.8, physicsClientId=self._cid)
                p.setJointMotorControl2(body, j, p.VELOCITY_CONTROL, targetVelocity=0.0,
                                        force=float(obj.joint_friction), physicsClientId=self._cid)
        for link in obj.parts:
            if link not in links:
                raise SimError(f"scene object {obj.name!r} ({obj.urdf}) has no link {link!r} to report")
            self._parts.setdefault(obj.name, []).append((f"{obj.name}_{link}", links[link]))

    def _reset_arm(self, arm: str, pose: np.ndarray) -> None:
        body, joints = self._bodies[arm], self._joint_index[arm]
        for k, name in enumerate(ARM_JOINTS):
            p.resetJointState(body, joints[name], float(pose[k]), physicsClientId=self._cid)
        for finger in FINGERS:
            p.resetJointState(body, joints[finger], float(pose[6]) / 2, physicsClientId=self._cid)
        self._targets[arm] = np.array(pose, dtype=np.float64)
        self._apply_targets(arm)

    # -- control --------------------------------------------------------------------------------------------
    def _apply_targets(self, arm: str) -> None:
        body, joints, target = self._bodies[arm], self._joint_index[arm], self._targets[arm]
        for k, name in enumerate(ARM_JOINTS):
            p.setJointMotorControl2(body, joints[name], p.POSITION_CONTROL, targetPosition=float(target[k]),
                                    force=float(_FORCE[k]), positionGain=_POSITION_GAIN, velocityGain=1.0,
                                    maxVelocity=float(_MAX_VELOCITY[k]), physicsClientId=self._cid)
        for finger in FINGERS:
            p.setJointMotorControl2(body, joints[finger], p.POSITION_CONTROL, targetPosition=float(target[6]) / 2,
                                    force=_FINGER_FORCE, positionGain=_POSITION_GAIN, velocityGain=1.0,
                                    maxVelocity=_FINGER_MAX_VELOCITY, physicsClientId=self._cid)

    def _arm(self, arm: str) -> int:
        if arm not in self._bodies:
            raise SimError(f"unknown arm {arm!r}; arms are {list(ARMS)}")
        return self._bodies[arm]

    def set_joint_targets(self, arm: str, targets: Sequence[float] | np.ndarray) -> tuple[np.ndarray, int]:
        """Command joint1..6 (rad) and the gripper opening (m); returns (the clamped targets, how many were
        clamped). A wrong length or a non-finite value raises and leaves the previous targets in place."""
        self._arm(arm)
        values = np.array(targets, dtype=np.float64)
        if values.shape != (len(JOINT_NAMES),):
            raise DimensionError(f"{arm}: targets must be {len(JOINT_NAMES)} values {JOINT_NAMES}, got shape {values.shape}")
        if not np.all(np.isfinite(values)):
            bad = [n for n, v in zip(JOINT_NAMES, values) if not np.isfinite(v)]
            raise NonFiniteError(f"{arm}: non-finite target for {bad}")
        clamped = np.clip(values, self._limits[:, 0], self._limits[:, 1])
        n_clamped = int(np.count_nonzero(clamped != values))
        self._targets[arm] = clamped
        self._apply_targets(arm)
        return clamped.copy(), n_clamped

    def joint_targets(self, arm: str) -> np.ndarray:
        self._arm(arm)
        return self._targets[arm].copy()

    @property
    def limits(self) -> np.ndarray:
        """(7, 2) lower/upper of joint1..6 (rad) and the gripper opening (m)."""
        return self._limits

    # -- stepping and state ---------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=self._cid)
            self._steps += 1
            self._draw_encoder_dither()

    def _draw_encoder_dither(self) -> None:
        """This step's dither of each reported position, -1, 0 or +1 counts: drawn once per physics step, so
        every reading within a step agrees and the draws do not depend on who reads how often."""
        counts = self._encoder_rng.integers(-1, 2, size=(len(ARMS), len(JOINT_NAMES)))
        for i, arm in enumerate(ARMS):
            self._encoder_dither[arm] = counts[i] * ENCODER_RESOLUTION

    @property
    def steps(self) -> int:
        return self._steps

    @property
    def sim_time_ns(self) -> int:
        return self._steps * STEP_NS

    @property
    def sim_time(self) -> float:
        """Seconds since reset (steps / 200)."""
        return self._steps / PHYSICS_HZ

    def joint_state(self, arm: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions, velocities, efforts), each (7,) in the driver layout; the gripper's position and
        velocity are the fingers' sums, its effort the mean finger force. Positions are encoder readings
        (whole counts of ENCODER_RESOLUTION plus this step's dither); `true_joint_positions` has the physics'."""
        body, joints = self._arm(arm), self._joint_index[arm]
        ids = [joints[n] for n in ARM_JOINTS] + [joints[f] for f in FINGERS]
        states = p.getJointStates(body, ids, physicsClientId=self._cid)
        pos = np.array([s[0] for s in states], dtype=np.float64)
        vel = np.array([s[1] for s in states], dtype=np.float64)
        eff = np.array([s[3] for s in states], dtype=np.float64)
        true = np.append(pos[:6], pos[6] + pos[7])
        counts = np.round(true / ENCODER_RESOLUTION)
        reading = counts * ENCODER_RESOLUTION + self._encoder_dither[arm]
        return reading, np.append(vel[:6], vel[6] + vel[7]), np.append(eff[:6], (eff[6] + eff[7]) / 2)

    def joint_positions(self, arm: str) -> np.ndarray:
        """The encoder readings of joint1..6 and the gripper (see joint_state)."""
        return self.joint_state(arm)[0]

    def true_joint_positions(self, arm: str) -> np.ndarray:
        """The physics' joint positions, without encoder quantization or noise (for tests and diagnostics)."""
        body, joints = self._arm(arm), self._joint_index[arm]
        states = p.getJointStates(body, [joints[n] for n in ARM_JOINTS] + [joints[f] for f in FINGERS],
                                  physicsClientId=self._cid)
        pos = np.array([s[0] for s in states], dtype=np.float64)
        return np.append(pos[:6], pos[6] + pos[7])

    def link_pose(self, arm: str, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World (position, quaternion xyzw) of an arm's link frame (e.g. 'tcp', 'link6', 'wrist_camera')."""
        body = self._arm(arm)
        if link not in self._link_index[arm]:
            raise SimError(f"{arm}: unknown link {link!r}; links are {sorted(self._link_index[arm])}")
        state = p.getLinkState(body, self._link_index[arm][link], computeForwardKinematics=True,
                               physicsClientId=self._cid)
        return np.array(state[4]), np.array(state[5])

    def forward_kinematics(self, arm: str, positions: np.ndarray, link: str = "tcp") -> np.ndarray:
        """World positions (T, 3) of an arm's link for joint positions (T, 7), as a robot computes its tcp from
        its joint states. Resets the arm to each row: use a world kept for this (it moves the arm)."""
        positions = np.atleast_2d(np.asarray(positions, dtype=np.float64))
        out = np.empty((len(positions), 3))
        for i, q in enumerate(positions):
            self._reset_arm(arm, q)
            out[i] = self.link_pose(arm, link)[0]
        return out

    def inverse_kinematics(self, arm: str, position: Sequence[float], orientation: Sequence[float],
                           seed: Sequence[float], link: str = "tcp", iterations: int = 3) -> np.ndarray:
        """joint1..6 (rad, clamped to the limits) that put `link` at the world `position` / `orientation`
        (quaternion xyzw), by PyBullet's damped least squares started from `seed` (joint1..6), not from the
        arm's current state: a pure function of its arguments, so a scripted expert built on it is
        deterministic and does not chase its own tracking error. Sub-millimetre within the workspace."""
        body = self._arm(arm)
        if link not in self._link_index[arm]:
            raise SimError(f"{arm}: unknown link {link!r}; links are {sorted(self._link_index[arm])}")
        # with currentPositions given, PyBullet takes the target in the base's (inertial) frame
        base_pos, base_orn = p.getBasePositionAndOrientation(body, physicsClientId=self._cid)
        inv_pos, inv_orn = p.invertTransform(base_pos, base_orn)
        local_pos, local_orn = p.multiplyTransforms(inv_pos, inv_orn, list(position), list(orientation))
        current = [float(v) for v in seed[:6]] + [FINGER_STROKE_HALF, FINGER_STROKE_HALF]
        for _ in range(int(iterations)):
            current = list(p.calculateInverseKinematics(
                body, self._link_index[arm][link], local_pos, local_orn, currentPositions=current,
                maxNumIterations=100, residualThreshold=1e-7, physicsClientId=self._cid))
        return np.clip(np.array(current[:6]), self._limits[:6, 0], self._limits[:6, 1])

    def object_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Object name -> (world position, quaternion xyzw) of its base, in the scene's order; an articulated
        object's parts (SceneObject.parts) follow it as 'object_link' -> the link's pose (its centre of mass
        frame, as PyBullet reports a base's)."""
        out = {}
        for name, body in self._objects.items():
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self._cid)
            out[name] = (np.array(pos), np.array(orn))
            for part, link in self._parts.get(name, ()):  # an articulated object's moving parts, right after it
                state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=self._cid)
                out[part] = (np.array(state[0]), np.array(state[1]))  # its centre of mass, as a base's
        return out

    def object_joints(self) -> dict[str, float]:
        """'object.joint' -> position (rad or m) of every movable joint of the scene's objects."""
        return {name: float(p.getJointState(body, j, physicsClientId=self._cid)[0])
                for name, (body, j) in self._object_joints.items()}

    def button_depth(self) -> float | None:
        """How far the button's cap is pushed down (m), None if the scene has no button."""
        if self._button_joint is None:
            return None
        return -float(p.getJointState(self._button_joint, 0, physicsClientId=self._cid)[0])

    def button_pressed(self) -> bool | None:
        """Whether the button's cap is down at least BUTTON_PRESSED_DEPTH; None if the scene has no button."""
        depth = self.button_depth()
        return None if depth is None else depth >= BUTTON_PRESSED_DEPTH

    # -- cameras --------------------------------------------------------------------------------------------
    def intrinsics(self, camera: str, width: int | None = None, height: int | None = None) -> CameraIntrinsics:
        spec = self._camera(camera)
        return spec.intrinsics(width or self.camera_width, height or self.camera_height)

    def _camera(self, camera: str) -> CameraSpec:
        if camera not in CAMERAS:
            raise SimError(f"unknown camera {camera!r}; cameras are {list(CAMERAS)}")
        return CAMERAS[camera]

    def view_matrix(self, camera: str) -> list[float]:
        spec = self._camera(camera)
        if spec.arm is None:
            return p.computeViewMatrix(spec.eye, spec.target, (0, 0, 1), physicsClientId=self._cid)
        eye, orn = self.link_pose(spec.arm, spec.link)
        rot = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        return p.computeViewMatrix(eye.tolist(), (eye + rot[:, 0]).tolist(), rot[:, 2].tolist(),
                                   physicsClientId=self._cid)

    def render(self, camera: str, width: int | None = None, height: int | None = None) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 of `camera` at the current state."""
        spec = self._camera(camera)
        w, h = int(width or self.camera_width), int(height or self.camera_height)
        projection = p.computeProjectionMatrixFOV(spec.vfov_deg, w / h, spec.near, spec.far,
                                                  physicsClientId=self._cid)
        view = self.view_matrix(camera)
        if self.renderer == "egl":
            with _quiet():  # the plugin prints its GL vendor on stdout when it (re)creates its context
                _, _, rgba, _, _ = p.getCameraImage(w, h, view, projection, shadow=0,
                                                    renderer=p.ER_BULLET_HARDWARE_OPENGL,
                                                    flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self._cid)
        else:
            _, _, rgba, _, _ = p.getCameraImage(w, h, view, projection, shadow=0, renderer=p.ER_TINY_RENDERER,
                                                flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self._cid)
        return np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3])

    # -- life cycle -----------------------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with _quiet():
            if self._egl_plugin >= 0:
                p.unloadPlugin(self._egl_plugin, physicsClientId=self._cid)
            p.disconnect(physicsClientId=self._cid)

    def __enter__(self) -> "BimanualWorld":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass
