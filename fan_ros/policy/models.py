"""Small policies: an observation vector -> a chunk of normalized 14-D actions.

Two action heads share one interface, `act(obs) -> (B, chunk, action_dim)`:

- `FlowMatchingPolicy` (the default, and the study's): like pi0/pi0.5 it predicts an action chunk by flow
  matching from unit Gaussian noise *in normalized space*. Training draws x_t = t * noise + (1 - t) * actions
  with t ~ Beta(1.5, 1) and fits the velocity noise - actions; acting integrates that field from t = 1 (pure
  noise) to t = 0 with a fixed number of Euler steps. Because the noise has unit scale in every dimension, the
  coordinate system matters the way it does in a VLA: targets far outside [-1, 1] (under-coverage) are far from
  where the noise starts; compressed targets (over-coverage) sit in a sliver of the noise's range, so the same
  error in normalized units is a larger share of the signal and, denormalized, a larger physical error.
  The network (FiLM-conditioned residual MLP) predicts the clean chunk by default (`prediction="sample"`; the
  velocity is then (x_t - a) / t and the loss the velocity error weighted by t^2); `prediction="velocity"`, pi0's
  own parameterization, is kept: at these network sizes it learned chunks about 6x less accurately (RMSE 0.19
  vs 0.033 in normalized units on press_button's training data after 3000 steps).
- `MlpPolicy` (regression): observation -> chunk by mean-squared error, kept to compare: an MSE regressor is
  nearly indifferent to an affine rescaling of its targets, which hides the effect the study exists to show.

Every model sees normalized inputs and produces normalized outputs; the statistics own the coordinate system.

`VisionPolicy` puts an image encoder (`ImageEncoder`: a small convolutional stack per camera ending in a
spatial soft-argmax, i.e. where in the frame each feature map is most active, as in visuomotor policies that
must localise objects) in front of either head: the head sees [observation vector, image features]. It is the
deployable policy's option (cameras instead of the simulator's object poses); the study stays low-dimensional.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import torch
from torch import nn
from .errors import PolicyError

__all__ = ["MlpPolicy", "FlowMatchingPolicy", "ImageEncoder", "VisionPolicy", "build_model", "HEADS"]


def _mlp(width_in: int, width_out: int, hidden: int, layers: int) -> nn.Sequential:
    blocks: list[nn.Module] = []
    width = width_in
    for _ in range(layers):
        blocks += [nn.Linear(width, hidden), nn.GELU()]
        width = hidden
    blocks.append(nn.Linear(width, width_out))
    return nn.Sequential(*blocks)


class MlpPolicy(nn.Module):
    """Regression head: (B, state_dim) -> (B, chunk, action_dim), trained by MSE."""

    kind = "mlp"

    def __init__(self, state_dim: int, action_dim: int, chunk: int = 1, hidden: int = 128, layers: int = 2) -> None:
        super().__init__()
        self.state_dim, self.action_dim, self.chunk = state_dim, action_dim, chunk
        self.hidden, self.layers = hidden, layers
        self.net = _mlp(state_dim, action_dim * chunk, hidden, layers)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """(B, state_dim) -> (B, chunk, action_dim)."""
        return self.net(state).view(-1, self.chunk, self.action_dim)

    def loss(self, obs: torch.Tensor, targets: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return torch.nn.functional.mse_loss(self(obs), targets)

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return self(obs)

    def config(self) -> dict[str, Any]:
        return {"kind": self.kind, "state_dim": self.state_dim, "action_dim": self.action_dim, "chunk": self.chunk,
                "hidden": self.hidden, "layers": self.layers}


class _FiLMBlock(nn.Module):
    """Residual MLP block whose normalized input is scaled and shifted by the flow time (FiLM): the velocity
    (x_t - a) / t depends multiplicatively on t, which a plain MLP over [obs, x_t, t] learns poorly."""

    def __init__(self, hidden: int, time_width: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(hidden, elementwise_affine=False)
        self.film = nn.Linear(time_width, 2 * hidden)
        self.mlp = nn.Sequential(nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, hidden))

    def forward(self, h: torch.Tensor, time: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(time).chunk(2, dim=1)
        return h + self.mlp(self.norm(h) * (1 + scale) + shift)


class FlowMatchingPolicy(nn.Module):
    """Flow-matching head: a velocity field v(x_t, t | obs) over flattened action chunks (pi0 convention:
    t = 1 is noise, t = 0 the data; x_t = t * noise + (1 - t) * actions, target velocity noise - actions).
    The network: [obs, x_t] -> hidden, `layers` residual blocks FiLM-conditioned on a sinusoidal embedding
    of t, -> velocity."""

    kind = "flow"
    TIME_FEATURES = 32

    PREDICTIONS = ("velocity", "sample")

    def __init__(self, state_dim: int, action_dim: int, chunk: int = 8, hidden: int = 256, layers: int = 3,
                 integration_steps: int = 10, prediction: str = "sample") -> None:
        super().__init__()
        if integration_steps < 1:
            raise PolicyError(f"integration_steps must be >= 1, got {integration_steps}")
        if prediction not in self.PREDICTIONS:
            raise PolicyError(f"prediction must be one of {self.PREDICTIONS}, got {prediction!r}")
        self.prediction = prediction
        self.state_dim, self.action_dim, self.chunk = state_dim, action_dim, chunk
        self.hidden, self.layers, self.integration_steps = hidden, layers, integration_steps
        width = action_dim * chunk
        self.inp = nn.Linear(state_dim + width, hidden)
        self.time_mlp = nn.Sequential(nn.Linear(self.TIME_FEATURES, hidden), nn.GELU())
        self.blocks = nn.ModuleList(_FiLMBlock(hidden, hidden) for _ in range(layers))
        self.out = nn.Sequential(nn.LayerNorm(hidden), nn.Linear(hidden, width))
        frequencies = torch.exp(torch.linspace(0.0, math.log(1000.0), self.TIME_FEATURES // 2))
        self.register_buffer("frequencies", frequencies, persistent=False)

    def _time(self, t: torch.Tensor) -> torch.Tensor:
        angles = t[:, None] * self.frequencies[None, :]
        return self.time_mlp(torch.cat([torch.sin(angles), torch.cos(angles)], dim=1))

    def velocity(self, obs: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """(B, state_dim), (B, chunk * action_dim), (B,) -> (B, chunk * action_dim)."""
        time = self._time(t)
        h = self.inp(torch.cat([obs, x_t], dim=1))
        for block in self.blocks:
            h = block(h, time)
        if self.prediction == "sample":  # the network predicts the clean chunk; its velocity is (x_t - a) / t
            return (x_t - self.out(h)) / t[:, None]
        return x_t + self.out(h)  # at t = 1 the velocity is x_t - a: the skip leaves the network -a to learn

    def loss(self, obs: torch.Tensor, targets: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        actions = targets.reshape(len(targets), -1)
        # noise from the (CPU) generator, then to the model's device: the same numbers on a CPU or a GPU
        noise = torch.randn(actions.shape, generator=generator, dtype=actions.dtype).to(actions.device)
        # pi0 samples t from Beta(1.5, 1), more weight on the noisy end: for u ~ U(0, 1), t = u^(2/3) has
        # exactly that density (1.5 t^0.5), drawn from our generator (torch's Beta sampler ignores generators)
        u = torch.rand(len(actions), generator=generator, dtype=actions.dtype).to(actions.device)
        t = 0.999 * u.pow(2.0 / 3.0) + 0.001
        x_t = t[:, None] * noise + (1.0 - t[:, None]) * actions
        velocity = self.velocity(obs, x_t, t)
        if self.prediction == "sample":  # the velocity loss weighted by t^2: the clean chunk's squared error
            return torch.mean(((velocity - (noise - actions)) * t[:, None]) ** 2)
        return torch.nn.functional.mse_loss(velocity, noise - actions)

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Integrate from unit Gaussian noise (t = 1) to actions (t = 0) with `integration_steps` Euler steps."""
        x = torch.randn((len(obs), self.chunk * self.action_dim), generator=generator, dtype=obs.dtype).to(obs.device)
        dt = 1.0 / self.integration_steps
        for i in range(self.integration_steps):
            t = torch.full((len(obs),), 1.0 - i * dt, dtype=obs.dtype, device=obs.device)
            x = x - dt * self.velocity(obs, x, t)
        return x.view(-1, self.chunk, self.action_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.act(obs)

    def frozen_act(self) -> Callable[[torch.Tensor, torch.Generator | None], torch.Tensor]:
        """`act` for weights that no longer change (a deployed checkpoint), about twice as fast: the time
        conditioning of every Euler step (its embedding, each block's FiLM scale and shift) depends on the step
        alone and the observation's share of the input layer on the call alone, so they are computed once, and
        the loop calls torch's functions directly (at this size a policy tick is mostly Python overhead; beside a
        busy process its p99 went over 10 ms). The same arithmetic as `act` up to float rounding and summation
        order (tested). Weights changed later are not seen: build it again."""
        functional = torch.nn.functional
        with torch.no_grad():
            dt = 1.0 / self.integration_steps
            steps = []
            for i in range(self.integration_steps):
                t = 1.0 - i * dt
                time = self._time(torch.full((1,), t, dtype=self.frequencies.dtype, device=self.frequencies.device))
                steps.append((t, [tuple(block.film(time).chunk(2, dim=1)) for block in self.blocks]))
            weight = self.inp.weight
            w_obs, w_x, bias = weight[:, :self.state_dim], weight[:, self.state_dim:], self.inp.bias
            blocks = [(b.norm.eps, b.mlp[0].weight, b.mlp[0].bias, b.mlp[2].weight, b.mlp[2].bias) for b in self.blocks]
            out_norm, out_linear = self.out[0], self.out[1]
        shape, sample = (self.hidden,), self.prediction == "sample"

        def act(obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
            x = torch.randn((len(obs), self.chunk * self.action_dim), generator=generator, dtype=obs.dtype).to(obs.device)
            with torch.no_grad():
                base = functional.linear(obs, w_obs, bias)
                for t, films in steps:
                    h = base + functional.linear(x, w_x)
                    for (scale, shift), (eps, w1, b1, w2, b2) in zip(films, blocks):
                        inner = functional.layer_norm(h, shape, eps=eps) * (1 + scale) + shift
                        h = h + functional.linear(functional.gelu(functional.linear(inner, w1, b1)), w2, b2)
                    out = functional.linear(functional.layer_norm(h, shape, out_norm.weight, out_norm.bias, out_norm.eps),
                                            out_linear.weight, out_linear.bias)
                    x = x - dt * ((x - out) / t if sample else x + out)
            return x.view(-1, self.chunk, self.action_dim)

        return act

    def config(self) -> dict[str, Any]:
        return {"kind": self.kind, "state_dim": self.state_dim, "action_dim": self.action_dim, "chunk": self.chunk,
                "hidden": self.hidden, "layers": self.layers, "integration_steps": self.integration_steps,
                "prediction": self.prediction}


HEADS = {"flow": FlowMatchingPolicy, "mlp": MlpPolicy}


class ImageEncoder(nn.Module):
    """(B, cameras, S, S, 3) uint8 frames -> (B, cameras * features). One convolutional stack shared by the
    cameras (with a learned per-camera embedding added to its output), ending in a spatial soft-argmax: each
    of `keypoints` feature maps becomes the expected (x, y) of its activation, plus its mean activation."""

    def __init__(self, cameras: int, size: int, features: int = 32, keypoints: int = 16) -> None:
        super().__init__()
        if size < 16:
            raise PolicyError(f"image_size must be at least 16 pixels, got {size}")
        self.cameras, self.size, self.features, self.keypoints = cameras, size, features, keypoints
        self.conv = nn.Sequential(
            nn.Conv2d(3, 16, 5, stride=2, padding=2), nn.GELU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.GELU(),
            nn.Conv2d(32, keypoints, 3, stride=1, padding=1),
        )
        self.project = nn.Linear(3 * keypoints, features)
        self.camera_embedding = nn.Parameter(torch.zeros(cameras, features))
        side = (size + 3) // 4  # two stride-2 convolutions
        grid = torch.linspace(-1.0, 1.0, side)
        self.register_buffer("grid_x", grid.repeat(side), persistent=False)
        self.register_buffer("grid_y", grid.repeat_interleave(side), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        b, c = images.shape[:2]
        if images.shape[1:] != (self.cameras, self.size, self.size, 3):
            raise PolicyError(f"images of shape {tuple(images.shape)}; the encoder takes (B, {self.cameras}, "
                             f"{self.size}, {self.size}, 3)")
        x = images.reshape(b * c, self.size, self.size, 3).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        maps = self.conv(x).flatten(2)  # (B*C, K, side*side)
        weights = torch.softmax(maps, dim=2)
        points = torch.cat([(weights * self.grid_x).sum(2), (weights * self.grid_y).sum(2), maps.mean(2)], dim=1)
        out = self.project(points).view(b, c, self.features) + self.camera_embedding
        return out.reshape(b, c * self.features)


class VisionPolicy(nn.Module):
    """An action head whose observation is extended by image features: [obs, ImageEncoder(images)]."""

    def __init__(self, head: nn.Module, encoder: ImageEncoder) -> None:
        super().__init__()
        self.head, self.encoder = head, encoder
        self.kind, self.chunk, self.action_dim = head.kind, head.chunk, head.action_dim

    def _observation(self, obs: torch.Tensor, images: torch.Tensor | None) -> torch.Tensor:
        if images is None:
            raise PolicyError(f"this policy sees {self.encoder.cameras} camera(s); no images were given")
        return torch.cat([obs, self.encoder(images)], dim=1)

    def loss(self, obs: torch.Tensor, targets: torch.Tensor, generator: torch.Generator | None = None,
             images: torch.Tensor | None = None) -> torch.Tensor:
        return self.head.loss(self._observation(obs, images), targets, generator)

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None,
            images: torch.Tensor | None = None) -> torch.Tensor:
        return self.head.act(self._observation(obs, images), generator)

    def config(self) -> dict[str, Any]:
        head = self.head.config()
        e = self.encoder
        return {**head, "state_dim": head["state_dim"] - e.cameras * e.features,
                "vision": {"cameras": e.cameras, "image_size": e.size, "features": e.features, "keypoints": e.keypoints}}


def build_model(config: Mapping[str, Any]) -> nn.Module:
    """The model a checkpoint's metadata describes (weights are loaded separately)."""
    kind = config.get("kind")
    vision = config.get("vision")
    if vision:
        try:
            encoder = ImageEncoder(int(vision["cameras"]), int(vision["image_size"]), int(vision.get("features", 32)),
                                   int(vision.get("keypoints", 16)))
        except KeyError as exc:
            raise PolicyError(f"model config's 'vision' lacks {exc.args[0]!r}") from exc
        head_config = {k: v for k, v in config.items() if k != "vision"}
        head_config["state_dim"] = int(config["state_dim"]) + encoder.cameras * encoder.features
        return VisionPolicy(build_model(head_config), encoder)
    try:
        if kind == "mlp":
            return MlpPolicy(int(config["state_dim"]), int(config["action_dim"]), int(config.get("chunk", 1)),
                             int(config.get("hidden", 128)), int(config.get("layers", 2)))
        if kind == "flow":
            return FlowMatchingPolicy(int(config["state_dim"]), int(config["action_dim"]), int(config.get("chunk", 8)),
                                      int(config.get("hidden", 256)), int(config.get("layers", 3)),
                                      int(config.get("integration_steps", 10)), str(config.get("prediction", "sample")))
    except KeyError as exc:
        raise PolicyError(f"model config of kind {kind!r} lacks {exc.args[0]!r}") from exc
    raise PolicyError(f"unknown model kind {kind!r} in checkpoint metadata; known kinds: {sorted(HEADS)}")
