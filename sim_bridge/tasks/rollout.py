"""The one control loop for experts and learned policies alike (`rollout`), its controllers and the
Trajectory it returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..errors import TaskError
from ..world import ARMS, READY_POSE, BimanualWorld
from .base import _READY14, Frame, Task, control_step

# -- the control loop ---------------------------------------------------------------------------------------
Controller = Callable[[dict], np.ndarray]


def expert_controller(task: Task, world: BimanualWorld) -> Controller:
    """The task's scripted expert as a controller (it looks at the world, not only the observation)."""
    return lambda obs: task.expert(world)


def hold_controller(obs: dict) -> np.ndarray:
    """Do nothing: command the measured position (the arms hold still)."""
    return np.asarray(obs["q"], dtype=np.float64).copy()


def ready_controller(obs: dict) -> np.ndarray:
    """Do nothing: command READY_POSE for both arms."""
    return _READY14.copy()


@dataclass
class Trajectory:
    """One rollout. Control step k: `q[k]` measured at t_k (`times[k]`), `targets[k]` the clamped targets sent
    then; `q` and `times` have one more row, the state at the end. With record_states, `states` (N, 3, 14:
    position, velocity, effort) at every physics step, `state_steps` their step numbers (0 = reset)."""

    task: str
    seed: int
    single_arm: bool
    times: np.ndarray
    q: np.ndarray
    targets: np.ndarray
    frames: list[Frame]
    score: float
    stages: list[tuple[str, float]]
    clamped: int = 0
    states: np.ndarray | None = None
    state_steps: np.ndarray | None = None
    images: list[dict[str, np.ndarray]] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.targets)


def _joint_state14(world: BimanualWorld) -> np.ndarray:
    parts = [world.joint_state(arm) for arm in ARMS]
    return np.stack([np.concatenate([p[i] for p in parts]) for i in range(3)])


def rollout(world: BimanualWorld, task: Task, seed: int, controller: Controller, *,
            horizon: int | None = None, record_states: bool = False,
            cameras: Sequence[str] = (), stop_at_full_score: bool = False) -> tuple[float, Trajectory]:
    """Reset the world for `task` from `seed` and run `controller` for the task's horizon (or `horizon`)
    control steps. The observation is {'q': (14,) measured positions, 't': sim time, 'step': k} plus 'images'
    (camera -> RGB array) when `cameras` are named. With `stop_at_full_score` the episode ends at the first
    frame where the rubric reaches 100 (it only rises, so the score is final; evaluation saves the rest).
    Returns (score, trajectory)."""
    task.reset(world, seed)
    steps = task.horizon if horizon is None else int(horizon)
    rubric = task.rubric()
    times, qs, targets, frames, images = [], [], [], [], []
    states: list[np.ndarray] = []
    clamped = 0
    if record_states:
        states.append(_joint_state14(world))
    for k in range(steps):
        frame = task.observe(world)
        rubric.update(frame)
        if stop_at_full_score and rubric.score >= 100.0:
            break
        frames.append(frame)
        obs: dict = {"q": frame.q.copy(), "t": world.sim_time, "step": k}
        if cameras:
            obs["images"] = {cam: world.render(cam) for cam in cameras}
            images.append(obs["images"])
        target = np.asarray(controller(obs), dtype=np.float64)
        if target.shape != (14,) or not np.all(np.isfinite(target)):
            raise TaskError(f"{task.name}: the controller must return 14 finite joint targets, got "
                            f"shape {target.shape}" + ("" if target.shape != (14,) else " with non-finite values"))
        if task.single_arm:
            target = np.concatenate([READY_POSE, target[7:]])
        sent = []
        for i, arm in enumerate(ARMS):
            values, n = world.set_joint_targets(arm, target[7 * i:7 * i + 7])
            sent.append(values)
            clamped += n
        times.append(world.sim_time)
        qs.append(frame.q)
        targets.append(np.concatenate(sent))
        while world.steps < control_step(k + 1):
            world.step()
            if record_states:
                states.append(_joint_state14(world))
    final = task.observe(world)
    rubric.update(final)
    frames.append(final)
    times.append(world.sim_time)
    qs.append(final.q)
    traj = Trajectory(task.name, int(seed), task.single_arm, np.array(times), np.array(qs), np.array(targets),
                      frames, rubric.score, list(rubric.reached), clamped,
                      np.array(states) if record_states else None,
                      np.arange(len(states)) if record_states else None, images)
    return rubric.score, traj
