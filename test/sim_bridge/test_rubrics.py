"""The rubrics every score rests on, judged beyond a perfect expert and a do-nothing controller:
- each rubric passes at most one stage per frame;
- each threshold of the contact tasks and stack_bowls is pinned from both sides on frames made here (a hair
  inside passes, a hair outside does not);
- near-miss controllers in the real simulator get exactly the partial score their stages define: a reach that
  never presses, a press that stops short of the pressed depth, a push that stops short of the goal line, a grasp
  that drops the bowl on the way.
(Mutants these kill: bench/results/mutants.md, issue 29.)"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.tasks import expert_controller, get_task, rollout
from sim_bridge.tasks.base import _T, TIP_BELOW_TCP, Frame, Rubric, Stage
from sim_bridge.world import BUTTON_PRESSED_DEPTH, READY_POSE

UPRIGHT = (0.0, 0.0, 0.0, 1.0)
Q = np.concatenate([READY_POSE, READY_POSE])


def frame(*, right_tcp, objects, gripper=0.0, button_depth=None, t=1.0) -> Frame:
    q = Q.copy()
    q[13] = gripper
    return Frame(t, q, {"left": np.array([0.2, 0.3, 0.3]), "right": np.asarray(right_tcp, dtype=float)},
                 {name: (np.asarray(pos, dtype=float), orn) for name, (pos, orn) in objects.items()}, button_depth)


def stage(task, name) -> Stage:
    return next(s for s in task.stages() if s.name == name)


def test_a_rubric_passes_at_most_one_stage_per_frame_and_only_in_order():
    frames = [press_frame(t=t) for t in (0.1, 0.2, 0.3, 0.4)]
    rubric = Rubric([Stage(n, p, lambda f: True, n) for n, p in (("a", 10), ("b", 20), ("c", 70))])
    rubric.update(frames[0])
    assert rubric.reached == [("a", 0.1)] and rubric.score == 10
    for f in frames[1:]:
        rubric.update(f)
    assert rubric.reached == [("a", 0.1), ("b", 0.2), ("c", 0.3)] and rubric.score == 100
    later_only = Rubric([Stage("first", 50, lambda f: False, ""), Stage("second", 50, lambda f: True, "")])
    later_only.update(frames[0])
    assert later_only.score == 0  # a later stage never counts before the one before it


# -- press_button ---------------------------------------------------------------------------------------------
BUTTON = np.array([0.45, -0.20, _T])


def press_frame(tip_offset=(0.0, 0.0, 0.03), gripper=0.0, depth=0.0, t=1.0):
    task = get_task("press_button")
    cap = BUTTON + [0, 0, task.CAP_TOP]
    tip = cap + np.asarray(tip_offset)
    return frame(right_tcp=tip + [0, 0, TIP_BELOW_TCP], objects={"button": (BUTTON, UPRIGHT)}, gripper=gripper,
                 button_depth=depth, t=t)


def test_press_button_thresholds_from_both_sides():
    task = get_task("press_button")
    reach, press, release = (stage(task, n).reached for n in ("reach", "press", "release"))
    assert reach(press_frame((0.0149, 0, 0.03))) and not reach(press_frame((0.0151, 0, 0.03)))  # 1.5 cm in xy
    assert reach(press_frame(gripper=0.0099)) and not reach(press_frame(gripper=0.0101))  # closed fingers
    assert reach(press_frame((0, 0, -0.0019))) and not reach(press_frame((0, 0, -0.0021)))  # not below the cap
    assert reach(press_frame((0, 0, 0.0799))) and not reach(press_frame((0, 0, 0.0801)))  # within 8 cm above
    assert press(press_frame(depth=BUTTON_PRESSED_DEPTH)) and not press(press_frame(depth=BUTTON_PRESSED_DEPTH - 1e-4))
    assert not press(press_frame(depth=0.0)) and not press(press_frame(depth=None))
    assert release(press_frame((0, 0, 0.0301), depth=0.0019))
    assert not release(press_frame((0, 0, 0.0301), depth=0.0021))  # the cap still down
    assert not release(press_frame((0, 0, 0.0299), depth=0.0))  # the fingers not yet 3 cm above it


# -- push_box -------------------------------------------------------------------------------------------------
def box_frame(box_xyz, tcp_xyz=(0.45, -0.45, _T + 0.03), gripper=0.04):
    return frame(right_tcp=tcp_xyz, objects={"box": (box_xyz, UPRIGHT)}, gripper=gripper)


def test_push_box_thresholds_from_both_sides():
    task = get_task("push_box")
    approach, push, at_goal, retreat = (stage(task, n).reached for n in ("approach", "push", "at_goal", "retreat"))
    rest_z = _T + task.HALF
    goal = task.GOAL_Y
    assert at_goal(box_frame((0.45, goal + 0.0299, rest_z))) and not at_goal(box_frame((0.45, goal + 0.0301, rest_z)))
    assert at_goal(box_frame((0.45, goal - 0.0299, rest_z))) and not at_goal(box_frame((0.45, goal - 0.0301, rest_z)))
    assert not at_goal(box_frame((0.45, goal, rest_z + 0.0101)))  # lifted off the table
    assert push(box_frame((0.45, task.MOVED_Y + 1e-4, rest_z))) and not push(box_frame((0.45, task.MOVED_Y - 1e-4, rest_z)))
    box = (0.45, -0.25, rest_z)
    behind = (0.45 + 0.019, -0.25 - task.HALF - 0.01, _T + 0.049)
    assert approach(box_frame(box, behind)) and not approach(box_frame(box, (0.45 + 0.021, *behind[1:])))
    assert not approach(box_frame(box, (behind[0], behind[1], _T + 0.051)))  # too high to push
    assert not approach(box_frame(box, behind, gripper=0.029)) and not approach(box_frame(box, behind, gripper=0.051))
    at = (0.45, goal, rest_z)
    assert retreat(box_frame(at, (0.45, goal - 0.1201, rest_z))) and not retreat(box_frame(at, (0.45, goal - 0.1199, rest_z)))


# -- stack_bowls ----------------------------------------------------------------------------------------------
def tilted(degrees: float):
    h = math.radians(degrees) / 2
    return (math.sin(h), 0.0, 0.0, math.cos(h))  # about x


def bowls_frame(a, b=(0.45, -0.05, _T + 0.01), tilt=0.0, tcp=None, gripper=0.0):
    a = np.asarray(a, dtype=float)
    return frame(right_tcp=a + [0, 0, 0.05] if tcp is None else tcp, gripper=gripper,
                 objects={"bowl_a": (a, tilted(tilt)), "bowl_b": (np.asarray(b, dtype=float), UPRIGHT)})


def test_stack_bowls_thresholds_from_both_sides():
    task = get_task("stack_bowls")
    lifted, above, stacked, released = (stage(task, n).reached for n in ("grasp_lift", "above", "stacked", "release"))
    b = np.array([0.45, -0.05, _T + 0.01])
    assert lifted(bowls_frame((0.4, -0.2, _T + 0.0301))) and not lifted(bowls_frame((0.4, -0.2, _T + 0.0299)))
    assert lifted(bowls_frame((0.4, -0.2, _T + 0.05), tilt=29)) and not lifted(bowls_frame((0.4, -0.2, _T + 0.05), tilt=31))
    far = np.array([0.4, -0.2, _T + 0.05])
    assert not lifted(bowls_frame(far, tcp=far + [0, 0, 0.0901]))  # not at the tcp: it fell, or was knocked up
    assert above(bowls_frame(b + [0.0249, 0, 0.0301])) and not above(bowls_frame(b + [0.0251, 0, 0.0301]))
    assert not above(bowls_frame(b + [0, 0, 0.0299]))
    inside = b + [0.0, 0.0, 0.01]
    assert stacked(bowls_frame(inside + [0.0199, 0, 0])) and not stacked(bowls_frame(inside + [0.0201, 0, 0]))
    assert stacked(bowls_frame(b + [0, 0, 0.0041])) and not stacked(bowls_frame(b + [0, 0, 0.0039]))  # in, not on it
    assert stacked(bowls_frame(b + [0, 0, 0.0299])) and not stacked(bowls_frame(b + [0, 0, 0.0301]))
    assert stacked(bowls_frame(inside, tilt=19)) and not stacked(bowls_frame(inside, tilt=21))
    assert released(bowls_frame(inside, tcp=inside + [0, 0, 0.0801], gripper=0.031))
    assert not released(bowls_frame(inside, tcp=inside + [0, 0, 0.0799], gripper=0.031))
    assert not released(bowls_frame(inside, tcp=inside + [0, 0, 0.0801], gripper=0.029))


# -- hang_cup ---------------------------------------------------------------------------------------------------
RACK = np.array([0.5, 0.1, _T])


def ring_frame(along, off_centre=0.0, lift=0.10, tcp=None, gripper=0.0, across=0.0):
    """The ring with its axis along the peg (`across` rad tilted away from it about x), its centre `off_centre`
    from the peg's axis (along x, across the peg), threaded `along` m from the post's axis, `lift` m over the
    table; the tcp `tcp` (default: at the ring's centre)."""
    from sim_bridge.assets_gen import RACK_PEG_TILT, RACK_PEG_Z

    t = RACK_PEG_TILT
    d = np.array([0.0, math.cos(t), math.sin(t)])  # the peg of a rack at yaw 0: its +y, tilted up
    root = RACK + [0, 0, RACK_PEG_Z]
    centre = root + along * d + [off_centre, 0, 0]
    centre[2] = centre[2] if lift is None else max(centre[2], _T + lift)  # (lift only moves the frame's table)
    angle = -(math.pi / 2 - t) + across  # the ring's z axis onto d: a rotation about x
    orn = (math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2))
    return frame(right_tcp=centre if tcp is None else tcp, gripper=gripper,
                 objects={"cup": (centre, orn), "rack": (RACK, UPRIGHT)})


def test_hang_cup_thresholds_from_both_sides():
    from sim_bridge.assets_gen import RACK_PEG, RACK_POST, RING_RADIUS, RING_WIRE

    task = get_task("hang_cup")
    lifted, threaded, hung, retreated = (stage(task, n).reached for n in ("grasp_lift", "threaded", "hung", "retreat"))
    on = 0.075  # threaded this far along the peg: well inside (post radius 0.012, peg length 0.10)
    assert threaded(ring_frame(on, lift=None))
    # through the hole, not beside it: the peg's axis within the ring's radius of its centre
    assert threaded(ring_frame(on, RING_RADIUS - 1e-4, lift=None)) and not threaded(ring_frame(on, RING_RADIUS + 1e-4, lift=None))
    # between the post and the peg's tip
    assert threaded(ring_frame(RACK_POST[0] + 1e-4, lift=None)) and not threaded(ring_frame(RACK_POST[0] - 1e-4, lift=None))
    assert threaded(ring_frame(RACK_PEG[1] - 1e-4, lift=None)) and not threaded(ring_frame(RACK_PEG[1] + 1e-4, lift=None))
    # a ring turned nearly edge-on to the peg is not threaded by it (|d . n| < 0.2)
    edge_on = math.acos(0.2)
    assert threaded(ring_frame(on, lift=None, across=edge_on - 0.01)) and not threaded(ring_frame(on, lift=None, across=edge_on + 0.01))
    # lifted: the ring's centre > 3 cm over the wire's half height off the table, at the tcp
    low = _T + RING_WIRE[1] / 2 + 0.03
    ring_at = lambda z, tcp_off=0.0: frame(right_tcp=np.array([0.4, -0.2, z + tcp_off]),  # noqa: E731
                                           objects={"cup": (np.array([0.4, -0.2, z]), UPRIGHT), "rack": (RACK, UPRIGHT)})
    assert lifted(ring_at(low + 1e-4)) and not lifted(ring_at(low - 1e-4))
    assert lifted(ring_at(low + 0.01, RING_RADIUS + 0.0199)) and not lifted(ring_at(low + 0.01, RING_RADIUS + 0.0201))
    # hung: threaded, the gripper open (> 2 cm), the tcp clear of the ring (> radius + 1 cm)
    centre = ring_frame(on, lift=None).objects["cup"][0]
    clear = centre + [RING_RADIUS + 0.0101, 0, 0]
    assert hung(ring_frame(on, lift=None, tcp=clear, gripper=0.0201))
    assert not hung(ring_frame(on, lift=None, tcp=clear, gripper=0.0199))
    assert not hung(ring_frame(on, lift=None, tcp=centre + [RING_RADIUS + 0.0099, 0, 0], gripper=0.03))
    assert not hung(ring_frame(on + 0.05, lift=None, tcp=clear, gripper=0.03))  # off the peg's tip: not threaded
    # retreat: still hung, the tcp > 10 cm from the ring
    assert retreated(ring_frame(on, lift=None, tcp=centre + [0.1001, 0, 0], gripper=0.03))
    assert not retreated(ring_frame(on, lift=None, tcp=centre + [0.0999, 0, 0], gripper=0.03))


# -- near misses in the simulator -----------------------------------------------------------------------------
SEEDS = (300, 301)  # not the demonstrations' (0..) nor test_tasks' (100.., 200..) seeds


def near_miss(name, **attributes):
    """The task's scripted expert with some of its plan's numbers changed (its rubric is untouched: the
    stages read only the thresholds, which these attributes are not)."""
    task = get_task(name)
    for key, value in attributes.items():
        setattr(task, key, value)
    return task


@pytest.mark.parametrize("press, expected", [(-0.01, 25), (0.003, 25)], ids=["hover_and_retreat", "press_short"])
def test_a_press_that_never_reaches_the_pressed_depth_scores_the_reach_only(world, press, expected):
    """The expert pushes the cap 9 mm (pressed at 6 mm): hovering 1 cm above it, or pushing 3 mm, then retreating,
    reaches the cap with closed fingers (25) and nothing after it."""
    task = near_miss("press_button", PRESS=press)
    for seed in SEEDS:
        score, traj = rollout(world, task, seed, expert_controller(task, world))
        assert score == expected and [n for n, _ in traj.stages] == ["reach"], (seed, traj.stages)
        assert max(f.button_depth or 0.0 for f in traj.frames) < BUTTON_PRESSED_DEPTH


def stop_when(task, world, done):
    """The expert until `done(world)`, then holding still where the arm is."""
    stopped: list[np.ndarray] = []

    def controller(obs):
        if stopped or done(world):
            if not stopped:
                stopped.append(np.asarray(obs["q"], dtype=float).copy())
            return stopped[0].copy()
        return task.expert(world)
    return controller


def test_a_push_that_stops_short_of_the_goal_scores_approach_and_push_only(world):
    task = get_task("push_box")
    short = task.GOAL_Y - 0.10  # 10 cm before the goal line (its tolerance is 3 cm)
    for seed in SEEDS:
        score, traj = rollout(world, task, seed, stop_when(task, world, lambda w: w.object_poses()["box"][0][1] > short))
        assert [n for n, _ in traj.stages] == ["approach", "push"] and score == 50, (seed, traj.stages)
        assert traj.frames[-1].objects["box"][0][1] < task.GOAL_Y - 0.05


def test_a_grasp_that_drops_the_bowl_on_the_way_scores_the_lift_only(world):
    """The expert's grasp and lift, then its fingers open while it carries the bowl towards the big one."""
    task = get_task("stack_bowls")
    for seed in SEEDS:
        expert = expert_controller(task, world)

        def drop(obs):
            target = expert(obs)
            if obs["t"] > 4.0:  # lifted by 3.8 s; over the big bowl at 5.0 s
                target[13] = 0.05
            return target

        score, traj = rollout(world, task, seed, drop)
        assert [n for n, _ in traj.stages] == ["grasp_lift"] and score == 25, (seed, traj.stages)
