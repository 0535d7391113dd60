"""Behaviour cloning in normalized coordinates: the statistics decide what the numbers mean, the model only
ever sees normalized states and predicts normalized action chunks.

`Learner` owns a model and its optimizer and trains on batches drawn from one or more sources (the current
task's data, the replay buffer); `train_bc` is the single-task case plus a checkpoint. The continual
experience-replay trainer (fan_ros.policy.continual) keeps one Learner across the stages of a stream.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch

from .errors import TrainingError
from ..core.protocols import Episode
from ..core.stats_file import NormStats
from .checkpoint import CheckpointMetadata, save_checkpoint
from .features import ObservationSpec, episode_arrays, episode_images
from .models import HEADS, build_model

__all__ = ["TrainConfig", "Learner", "FitReport", "train_bc", "save_learner", "check_device"]


@dataclass(frozen=True)
class TrainConfig:
    head: str = "flow"  # "flow" (flow matching, as pi0/pi0.5) or "mlp" (MSE regression)
    chunk: int = 1
    hidden: int = 128
    layers: int = 2
    steps: int = 2000
    batch_size: int = 256
    lr: float = 1e-3
    seed: int = 0
    integration_steps: int = 10  # flow head: Euler steps from noise to actions
    prediction: str = "sample"  # flow head: what the network outputs, "sample" (the clean chunk) or "velocity"
    # exponential moving average of the weights, used for acting and saved in checkpoints (0 = off): the last
    # optimizer steps of a flow head jitter around the minimum, the average sits in it (openpi keeps EMA weights
    # for pi0 too); 0.999 averages over the last ~1000 steps
    ema_decay: float = 0.0
    # where the model trains: "cpu", or "cuda" where torch sees a GPU (the random streams stay on the CPU, so a
    # run draws the same batches and noise on either; the weights and the arithmetic move)
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.head not in HEADS:
            raise TrainingError(f"unknown action head {self.head!r}; choose one of {sorted(HEADS)}")
        if min(self.chunk, self.hidden, self.layers, self.batch_size, self.integration_steps) < 1 or self.steps < 0:
            raise TrainingError(f"training config needs positive sizes and steps >= 0, got {self}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise TrainingError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if self.device not in ("cpu", "cuda") and not self.device.startswith("cuda:"):
            raise TrainingError(f"device must be cpu or cuda[:N], got {self.device!r}")

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out.pop("device")  # where it ran does not change what was trained (beyond float rounding)
        return out


def check_device(device: str) -> None:
    """Refuse a GPU device where torch sees none, with what torch this is."""
    if device != "cpu" and not torch.cuda.is_available():
        raise TrainingError(f"device {device!r} asked for, but torch sees no GPU here (torch {torch.__version__}, "
                       f"CUDA build: {torch.version.cuda or 'no'}); use --device cpu")


@dataclass(frozen=True)
class FitReport:
    steps: int
    samples: int  # training samples drawn (steps x batch size)
    seconds: float
    final_loss: float  # mean loss over the last 10% of steps
    replay_batches: int
    probe_seconds: float = 0.0  # spent in `probe` calls (not counted in `seconds`)

    @property
    def samples_per_second(self) -> float:
        return self.samples / self.seconds if self.seconds > 0 else float("nan")


class Learner:
    """A policy model, its optimizer and its random streams; deterministic under config.seed."""

    def __init__(self, spec: ObservationSpec, config: TrainConfig, action_dim: int = 14,
                 init: Mapping[str, torch.Tensor] | None = None) -> None:
        """`init`: weights to start from (a pretrained base, e.g. fan_ros.study.pretrain) instead of a random
        initialisation; the optimizer starts fresh either way."""
        torch.manual_seed(config.seed)
        self.spec, self.config = spec, config
        # the same constructor a checkpoint's metadata goes through, so training and loading build one model
        model_config: dict[str, Any] = {"kind": config.head, "state_dim": spec.dim, "action_dim": action_dim,
                                        "chunk": config.chunk, "hidden": config.hidden, "layers": config.layers,
                                        "integration_steps": config.integration_steps, "prediction": config.prediction}
        if spec.cameras:
            model_config["vision"] = {"cameras": len(spec.cameras), "image_size": spec.image_size}
        check_device(config.device)
        self.device = torch.device(config.device)
        self.model: torch.nn.Module = build_model(model_config)
        if init is not None:
            try:
                self.model.load_state_dict(dict(init))
            except RuntimeError as exc:  # missing or unexpected keys, other shapes
                raise TrainingError(f"the initial weights do not fit this model ({model_config['kind']}, observation "
                               f"{spec.dim} dims, chunk {config.chunk}): {str(exc).splitlines()[0]}") from exc
        self.model.to(self.device)
        self.optimizer = torch.optim.AdamW(self.model.parameters(), lr=config.lr)
        # the averaged weights: a second model of the same construction, what act() and checkpoints use
        self.ema: torch.nn.Module | None = None
        self._ema_updates = 0
        if config.ema_decay > 0:
            self.ema = build_model(model_config)
            self.ema.to(self.device)
            self.ema.load_state_dict(self.model.state_dict())
            self.ema.eval()
            for parameter in self.ema.parameters():
                parameter.requires_grad_(False)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.total_steps = 0

    def fit(self, current: tuple[np.ndarray, ...], steps: int,
            buffer: tuple[np.ndarray, ...] | None = None, from_buffer: np.ndarray | None = None, *,
            schedule: tuple[int, int] | None = None,
            on_step: Callable[[int, float], None] | None = None,
            probe: Callable[[int], None] | None = None, probe_every: int = 0) -> FitReport:
        """`steps` optimizer steps; step i draws its batch from `buffer` when from_buffer[i], else from `current`.
        A source is (observations, target chunks) or, for a policy with cameras, (observations, target chunks,
        images) with rows aligned. The learning rate follows one warm-up + cosine schedule over the fit, or,
        with `schedule=(done, total)`, steps done..done+steps of a schedule over `total` steps (a run fitted in
        pieces, e.g. to score it along the way, follows the same rates as one fit of `total` steps).
        `on_step(steps done, loss)` is called after every step (progress reports). `probe(step)` (with
        `probe_every` > 0) is called where `step`, counted on the schedule (done + steps of this fit), is a
        multiple of `probe_every`, and at the end of the fit; at step 0 only when the schedule starts here (a
        fit in pieces probes each boundary once). It must leave the model and the random streams alone (e.g.
        `heldout_loss`); its time is reported apart (FitReport.probe_seconds), not as training time."""
        offset, total = (0, steps) if schedule is None else (int(schedule[0]), int(schedule[1]))
        if offset < 0 or offset + steps > total:
            raise TrainingError(f"fit: schedule {schedule} does not contain {steps} steps")
        if probe_every < 0:
            raise TrainingError(f"fit: probe_every must be >= 0, got {probe_every}")
        probe_seconds = 0.0

        def maybe_probe(done: int) -> None:
            nonlocal probe_seconds
            at = offset + done
            if probe is None or probe_every == 0 or (done == 0 and offset > 0):
                return
            if at % probe_every == 0 or done == steps:
                began = time.perf_counter()
                probe(at)
                probe_seconds += time.perf_counter() - began

        for source in (current,) + ((buffer,) if buffer is not None else ()):
            if len(source) != (3 if self.spec.cameras else 2) or len({len(a) for a in source}) != 1:
                raise TrainingError(f"fit: a source must be {'(obs, targets, images)' if self.spec.cameras else '(obs, targets)'} "
                               f"with one row each, got {len(source)} arrays of lengths {[len(a) for a in source]}")
        def on_device(arrays):
            return tuple(torch.from_numpy(np.ascontiguousarray(a)).to(self.device) for a in arrays)

        sources = [on_device(current)]
        if buffer is not None:
            sources.append(on_device(buffer))
        if from_buffer is None:
            from_buffer = np.zeros(steps, dtype=bool)
        if len(from_buffer) != steps or (from_buffer.any() and buffer is None):
            raise TrainingError("fit: from_buffer must have one entry per step and needs a buffer where True")
        maybe_probe(0)
        self.model.train()
        started = time.perf_counter()
        losses = []
        # each fit (a stage of a stream, or a single-task run) decays the learning rate from lr to lr/20 on a
        # cosine, after a short warm-up: fine-tuning that ends at a small rate is what a flow head needs
        warmup = max(1, total // 20)
        for step in range(steps):
            at = offset + step
            fraction = at / max(total - 1, 1)
            scale = min(1.0, (at + 1) / warmup) * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * fraction)))
            for group in self.optimizer.param_groups:
                group["lr"] = float(self.config.lr * scale)  # a Python float: the state saves as plain data
            x, y, *images = sources[1 if from_buffer[step] else 0]
            index = torch.from_numpy(self.rng.integers(0, len(x), self.config.batch_size)).to(self.device)
            if images:
                loss = self.model.loss(x[index], y[index], self.generator, images[0][index])
            else:
                loss = self.model.loss(x[index], y[index], self.generator)
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            self._update_ema()
            losses.append(loss.item())
            if on_step is not None:
                on_step(step + 1, losses[-1])
            if probe is not None and step + 1 < steps:  # (the last one after the fit's clock stops)
                maybe_probe(step + 1)
        seconds = time.perf_counter() - started - probe_seconds
        self.total_steps += steps
        self.model.eval()
        if steps > 0:
            maybe_probe(steps)
        tail = losses[-max(1, steps // 10):] if losses else [float("nan")]
        return FitReport(steps, steps * self.config.batch_size, seconds, float(np.mean(tail)),
                         int(from_buffer.sum()), probe_seconds)

    def _update_ema(self) -> None:
        if self.ema is None:
            return
        self._ema_updates += 1
        # the usual warm-up: early on, average over the steps taken so far rather than over the initial weights
        decay = min(self.config.ema_decay, (1 + self._ema_updates) / (10 + self._ema_updates))
        with torch.no_grad():
            for averaged, current in zip(self.ema.state_dict().values(), self.model.state_dict().values()):
                if averaged.dtype.is_floating_point:
                    averaged.mul_(decay).add_(current, alpha=1 - decay)
                else:
                    averaged.copy_(current)

    def training_state(self) -> dict[str, Any]:
        """Everything that decides how training goes on from here: weights (raw and EMA), optimizer moments,
        both random streams and the step counters; `load_training_state` of it continues exactly as this
        learner would (torch.save / torch.load(weights_only=True) carry it)."""
        return {"model": self.model.state_dict(), "ema": None if self.ema is None else self.ema.state_dict(),
                "optimizer": self.optimizer.state_dict(), "rng": self.rng.bit_generator.state,
                "generator": self.generator.get_state(), "total_steps": self.total_steps,
                "ema_updates": self._ema_updates}

    def load_training_state(self, state: Mapping[str, Any]) -> None:
        if (state.get("ema") is None) != (self.ema is None):
            raise TrainingError("training state: EMA weights present in one of the state and this learner only")
        self.model.load_state_dict(state["model"])
        if self.ema is not None:
            self.ema.load_state_dict(state["ema"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"])
        self.total_steps, self._ema_updates = int(state["total_steps"]), int(state["ema_updates"])
        self.model.eval()

    def heldout_loss(self, arrays: tuple[np.ndarray, ...], seed: int) -> float:
        """The training objective of the acting weights (the EMA ones when kept) on `arrays` ((observations,
        target chunks[, images]) under some statistics, e.g. held-out episodes), in one batch with its own
        generator seeded with `seed`: the flow head's noise and times are the same numbers at every call with
        the same seed and rows, so losses along a run compare weights, not draws. Touches neither the weights
        nor the learner's random streams."""
        model = self.acting_model
        was_training = model.training
        model.eval()
        generator = torch.Generator().manual_seed(int(seed))
        x, y, *images = (torch.from_numpy(np.ascontiguousarray(a)).to(self.device) for a in arrays)
        try:
            with torch.no_grad():
                loss = model.loss(x, y, generator, images[0]) if images else model.loss(x, y, generator)
        finally:
            model.train(was_training)
        return float(loss.item())

    @property
    def acting_model(self) -> torch.nn.Module:
        """The weights that act and are saved: the EMA ones when the config keeps them."""
        return self.model if self.ema is None else self.ema

    def act(self, obs: np.ndarray, generator: torch.Generator | None = None,
            images: np.ndarray | None = None) -> np.ndarray:
        """(B, spec.dim) observations [+ (B, cameras, S, S, 3) uint8 images] -> (B, chunk, 14) normalized actions."""
        model = self.acting_model
        with torch.inference_mode():
            x = torch.from_numpy(np.asarray(obs, dtype=np.float32)).to(self.device)
            if self.spec.cameras:
                frames = None if images is None else torch.from_numpy(np.ascontiguousarray(images)).to(self.device)
                out = model.act(x, generator, frames)
            else:
                out = model.act(x, generator)
        return out.cpu().numpy().astype(np.float64)


def save_learner(learner: Learner, out: str, stats: NormStats, protocol: str, tasks: Sequence[str] = (),
                 single_arm: bool = False, training: Mapping[str, Any] | None = None):
    """A checkpoint of the learner's model, stamped with the statistics' fingerprint and the observation spec."""
    model_config = {**learner.model.config(), "observation": learner.spec.to_json()}
    weights = learner.acting_model.state_dict()
    metadata = CheckpointMetadata(
        fingerprint=stats.fingerprint, protocol=protocol, model=model_config, tasks=tuple(tasks), single_arm=single_arm,
        training={"config": learner.config.to_json(), "optimizer_steps": learner.total_steps, **dict(training or {})},
    )
    return save_checkpoint(out, weights, metadata)


def train_bc(episodes: Sequence[Episode], stats: NormStats, config: TrainConfig, protocol: str, out: str,
             tasks: Sequence[str] = (), single_arm: bool = False,
             spec: ObservationSpec | None = None,
             on_step: Callable[[int, float], None] | None = None) -> tuple[Learner, float]:
    """Fit a policy on one task's episodes (loaded with at_actions) under `stats`; save a checkpoint;
    return (learner, final loss). `on_step(steps done, loss)` follows the training (Learner.fit)."""
    spec = spec or ObservationSpec(state_dim=len(stats.state.names))
    learner = Learner(spec, config, action_dim=len(stats.action.names))
    arrays = episode_arrays(episodes, stats, spec, config.chunk)
    if spec.cameras:
        arrays = (*arrays, episode_images(episodes, spec))
    report = learner.fit(arrays, config.steps, on_step=on_step)
    save_learner(learner, out, stats, protocol, tasks, single_arm,
                 {"episodes": len(episodes), "final_loss": report.final_loss,
                  "samples_per_second": report.samples_per_second,
                  "objective": "flow matching on normalized action chunks" if config.head == "flow"
                  else "mse on normalized action chunks"})
    return learner, report.final_loss
