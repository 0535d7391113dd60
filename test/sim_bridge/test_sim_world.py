"""The PyBullet world without ROS: assets, determinism, clamping, the gripper, cameras."""

import math
from pathlib import Path
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from sim_bridge import assets_gen
from sim_bridge.errors import SceneError
from sim_bridge.scenes import SCENES, sample_layout
from sim_bridge.world import ARMS, CAMERAS, JOINT_NAMES, READY_POSE, STEP_NS, BimanualWorld, joint_limits

# PyBullet's joint limits are soft: a target on the limit may be passed by this much (m or rad).
SOFT_LIMIT_SLACK = 1e-4


def test_committed_assets_are_what_the_generator_writes():
    for name, text in assets_gen.generate().items():
        assert (assets_gen.ASSETS_DIR / name).read_text(encoding="utf-8") == text, f"{name} is stale: run python -m sim_bridge.assets_gen"


def test_urdf_limits_are_the_embodiment_limits_and_the_gripper_strokes_sum_to_the_opening():
    robot = ET.parse(assets_gen.ASSETS_DIR / "piper_x.urdf").getroot()
    limits = {j.get("name"): (float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
              for j in robot.findall("joint") if j.find("limit") is not None}
    expected = joint_limits()
    for k, name in enumerate(JOINT_NAMES[:6]):
        assert limits[name] == tuple(expected[k])
    strokes = [limits[f] for f in ("gripper_finger1", "gripper_finger2")]
    assert sum(hi for _, hi in strokes) == pytest.approx(expected[6, 1]) and all(lo == 0 for lo, _ in strokes)
    origins = {j.get("name"): j.find("origin").get("xyz") for j in robot.findall("joint")}
    assert origins["joint1"] == "0 0 0.123" and origins["joint3"] == "0.28503 0 0" and origins["joint4"] == "0.27264 0 0"
    assert origins["joint5"] == "0.076857 0.000624 0" and origins["joint6"] == "0.035 0 0"


def test_wrist_camera_eye_is_outside_every_link(world):
    import pybullet as p

    for arm in ARMS:
        eye, _ = world.link_pose(arm, "wrist_camera")
        body = world._bodies[arm]
        for link in range(-1, p.getNumJoints(body, physicsClientId=world._cid)):
            lo, hi = p.getAABB(body, link, physicsClientId=world._cid)
            if np.max(np.subtract(hi, lo)) < 0.01:  # the geometry-free marker links (tcp, wrist_camera)
                continue
            # world-aligned boxes are larger than the links: outside them is outside the link
            assert not np.all((np.array(lo) < eye) & (eye < np.array(hi))), f"{arm} eye inside link {link}'s box"
    # the camera housing (visual only: PyBullet's boxes above ignore visuals) must not contain the eye either:
    # every box visual of link6 in the URDF, in link6's frame, leaves CAMERA_EYE outside
    urdf = ET.parse(Path(assets_gen.ASSETS_DIR) / "piper_x.urdf").getroot()
    link6 = next(link for link in urdf.iter("link") if link.get("name") == "link6")
    boxes = [v for v in link6.iter("visual") if v.find("geometry/box") is not None]
    assert len(boxes) >= 2, "link6 has its body and the camera housing"
    eye = np.array(assets_gen.CAMERA_EYE)
    for visual in boxes:
        origin = visual.find("origin")
        assert [float(v) for v in origin.get("rpy").split()] == [0.0, 0.0, 0.0]
        centre = np.array([float(v) for v in origin.get("xyz").split()])
        half = np.array([float(v) for v in visual.find("geometry/box").get("size").split()]) / 2
        assert np.any(np.abs(eye - centre) >= half), f"the eye is inside link6's visual box at {centre}"


def _run(world, seed, scene="tabletop", steps=240):
    """A fixed command sequence; the joint and object trajectory as one float64 array."""
    world.reset(seed, scene)
    rng = np.random.default_rng(1234)
    rows = []
    for k in range(steps):
        if k % 7 == 0:
            for arm in ARMS:
                world.set_joint_targets(arm, READY_POSE + rng.normal(0, 0.25, 7) * [1, 1, 1, 1, 1, 1, 0.1])
        world.step()
        poses = [np.concatenate(v) for v in world.object_poses().values()]
        rows.append(np.concatenate([world.joint_positions("left"), world.joint_positions("right"), *poses]))
    return np.array(rows)


def test_same_seed_same_commands_is_bitwise_identical(world):
    first = _run(world, seed=7)
    world.render("front")  # rendering in between must not disturb the physics
    again = _run(world, seed=7)
    other = BimanualWorld(seed=7, renderer="tiny")
    try:
        fresh = _run(other, seed=7)
    finally:
        other.close()
    assert first.tobytes() == again.tobytes() == fresh.tobytes()
    assert world.sim_time_ns == 240 * STEP_NS and world.sim_time == pytest.approx(1.2)
    assert not np.array_equal(_run(world, seed=8)[0], first[0])  # another seed, another layout


def test_layouts_come_from_the_seed_and_stay_on_the_table():
    for scene in SCENES:
        for seed in range(20):
            a, b = sample_layout(scene, seed), sample_layout(scene, seed)
            assert [p.tolist() for _, p in a] == [p.tolist() for _, p in b]
            for obj, (x, y, _, _) in a:
                x0, x1, y0, y1 = obj.region
                assert x0 <= x <= x1 and y0 <= y <= y1
    with pytest.raises(SceneError, match="unknown scene"):
        sample_layout("kitchen", 0)


def test_targets_beyond_the_limits_are_clamped_counted_and_never_exceeded(world):
    world.reset(0, "empty")
    limits = world.limits
    command = READY_POSE + np.array([5.0, 0.0, 0.0, -3.0, 0.0, 5.0, 0.2])
    clamped, n = world.set_joint_targets("right", command)
    assert n == 4
    assert clamped[0] == limits[0, 1] and clamped[3] == limits[3, 0] and clamped[5] == limits[5, 1]
    assert clamped[6] == limits[6, 1]
    assert np.array_equal(clamped[[1, 2, 4]], command[[1, 2, 4]])
    for _ in range(400):
        world.step()
        q = world.joint_positions("right")
        assert np.all(q >= limits[:, 0] - SOFT_LIMIT_SLACK) and np.all(q <= limits[:, 1] + SOFT_LIMIT_SLACK), q
    assert q[0] == pytest.approx(limits[0, 1], abs=2e-3) and q[3] == pytest.approx(limits[3, 0], abs=2e-3)
    inside, n = world.set_joint_targets("left", READY_POSE)
    assert n == 0 and np.array_equal(inside, READY_POSE)


def test_bad_targets_raise_and_keep_the_previous_ones(world):
    world.reset(0, "empty")
    before = world.joint_targets("left")
    with pytest.raises(ValueError, match="non-finite"):
        world.set_joint_targets("left", [math.nan] + [0.0] * 6)
    with pytest.raises(ValueError, match="7 values"):
        world.set_joint_targets("left", [0.0] * 6)
    assert np.array_equal(world.joint_targets("left"), before)


def test_gripper_opening_spans_zero_to_seven_centimetres(world):
    world.reset(0, "empty")
    readings = {}
    for target in (-0.05, 0.0, 0.035, 0.07, 0.5):
        pose = READY_POSE.copy()
        pose[6] = target
        clamped, _ = world.set_joint_targets("left", pose)
        world.step(200)
        readings[target] = world.joint_positions("left")[6]
        assert 0.0 - SOFT_LIMIT_SLACK <= readings[target] <= 0.07 + SOFT_LIMIT_SLACK
        assert readings[target] == pytest.approx(clamped[6], abs=1e-3)
    assert readings[-0.05] == pytest.approx(0.0, abs=1e-3) and readings[0.5] == pytest.approx(0.07, abs=1e-3)
    assert readings[0.035] == pytest.approx(0.035, abs=1e-3)


def test_cameras_render_96x96_rgb_with_content_and_wrist_cameras_follow_the_wrist(world):
    world.reset(0, "tabletop")
    for cam in CAMERAS:
        image = world.render(cam)
        assert image.shape == (96, 96, 3) and image.dtype == np.uint8 and image.flags.c_contiguous
        assert image.std() > 5 and len(np.unique(image.reshape(-1, 3), axis=0)) >= 4, cam
        k = world.intrinsics(cam)
        assert (k.width, k.height, k.cx, k.cy) == (96, 96, 47.5, 47.5) and k.fx == k.fy > 0
    assert world.render("front", 160, 120).shape == (120, 160, 3)
    before = world.render("right_wrist")
    pose = READY_POSE.copy()
    pose[0] = 0.8
    world.set_joint_targets("right", pose)
    world.step(200)
    assert not np.array_equal(world.render("right_wrist"), before)
    assert world.renderer in ("egl", "tiny")


def test_without_the_egl_plugin_auto_falls_back_to_tiny_and_egl_is_refused(monkeypatch):
    import sim_bridge.world as world_module
    from sim_bridge.errors import RendererError

    monkeypatch.setattr(world_module, "_egl_plugin_path", lambda: None)
    with BimanualWorld(scene="empty", renderer="auto", camera_width=320, camera_height=240) as w:
        assert w.renderer == "tiny" and "not installed" in w.renderer_note
        assert w.render("head").std() > 0
    with pytest.raises(RendererError, match="EGL renderer unavailable"):
        BimanualWorld(scene="empty", renderer="egl")


def test_auto_picks_tiny_for_small_frames():
    with BimanualWorld(scene="empty", renderer="auto", camera_width=96, camera_height=96) as w:
        assert w.renderer == "tiny" and "outruns EGL" in w.renderer_note
        assert w.render("front").shape == (96, 96, 3)


def test_schedules_fall_on_the_ceiling_steps_and_agree_with_control_boundaries():
    from sim_bridge.schedule import Schedule

    thirty = Schedule(30.0)
    assert [n for n in range(41) if thirty.due(n)] == [0, 7, 14, 20, 27, 34, 40]
    assert [Schedule(30.0).step_of(k) for k in range(7)] == [0, 7, 14, 20, 27, 34, 40]
    every = Schedule(200.0)
    assert all(every.due(n) for n in range(50))
    ten = Schedule(10.0)
    assert [n for n in range(61) if ten.due(n)] == [0, 20, 40, 60]
    with pytest.raises(ValueError):
        Schedule(400.0)


def test_world_runs_without_rclpy():
    import subprocess
    import sys

    code = r"""
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {"rclpy", "rosidl_runtime_py", "sensor_msgs", "torch"}:
            raise ImportError(f"blocked: {name}")
sys.meta_path.insert(0, Block())
from sim_bridge.world import BimanualWorld
with BimanualWorld(scene="press_button", renderer="tiny") as w:
    w.step(10)
    print("OK", w.render("front").shape, w.button_depth() is not None)
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "OK (96, 96, 3) True" in result.stdout


def test_the_calibration_routine_is_tracked_on_the_simulated_arms_without_stalling():
    """The scripted calibration routine played on the simulated robot (as `fan_ros study` records q(C)): every
    joint follows within 0.15 rad but for brief contacts, so the recorded actions (command minus measured)
    are motion, not a stall. Poses below the table once made joints lag by up to 1.9 rad for seconds."""
    from fan_ros.config import load_embodiment
    from fan_ros.calibration.routine import calibration_routine
    from fan_ros.study.demos import _calibration_task
    from sim_bridge.tasks import rollout

    embodiment = load_embodiment()
    with BimanualWorld(0, "empty", renderer="tiny") as world:
        for trajectory in calibration_routine(embodiment, 0):
            task = _calibration_task(trajectory)
            _, played = rollout(world, task, 0, lambda obs: task.expert(world))
            lag = np.abs(played.targets - played.q[:-1])
            assert lag.max() < 0.5, f"{trajectory.name}: a joint lags {lag.max():.2f} rad"
            lagging = (lag > 0.15).any(axis=1).mean()
            assert lagging < 0.06, f"{trajectory.name}: {lagging:.0%} of the steps lag more than 0.15 rad"
