"""Policy backends for the policy node: something that maps a normalized observation to a chunk of
normalized actions. Pluggable: `make_backend(kind, **params)`; each reports the fingerprint it expects."""

from __future__ import annotations

from typing import Any, Mapping, Protocol

import numpy as np

from .checkpoint import CheckpointMetadata, check_model_fits_weights, load_metadata, load_tensors
from .errors import CheckpointError, PolicyError
from .features import ObservationSpec, encode_observations, prepare_images
from .threads import torch_threads

__all__ = ["Backend", "TorchBackend", "make_backend", "BACKENDS"]


class Backend(Protocol):
    metadata: CheckpointMetadata

    def infer(self, observation: Mapping[str, Any]) -> np.ndarray:
        """observation['state']: normalized (14,) -> normalized actions (H, 14)."""


class TorchBackend:
    """A fan_ros checkpoint run in this process with torch (CPU)."""

    def __init__(self, checkpoint: str) -> None:
        import torch

        from .models import build_model

        self.metadata = load_metadata(checkpoint)
        check_model_fits_weights(checkpoint, self.metadata.model)  # before anything of the declared size exists
        self.model = build_model(self.metadata.model)
        try:
            self.model.load_state_dict(load_tensors(checkpoint, self.metadata.fingerprint))
        except RuntimeError as exc:  # torch lists every mismatched tensor, one per line: keep the message one line
            raise CheckpointError(f"{checkpoint}: weights do not fit the model in metadata.json "
                                  f"({' '.join(str(exc).split())})") from exc
        self.model.eval()
        self.spec = ObservationSpec.from_json(self.metadata.model.get("observation"), int(self.metadata.model["state_dim"]))
        self.task = self.metadata.tasks[0] if self.metadata.tasks else ""
        torch_threads("inference")  # one control loop, small model: a second thread only waits (threads.py)
        self._torch = torch
        # the weights are loaded for good: a flow head integrates with its time conditioning computed once
        self._act = self.model.frozen_act() if hasattr(self.model, "frozen_act") else self.model.act

    @property
    def cameras(self) -> list[str]:
        """The camera namespaces the model sees (empty for a low-dimensional policy)."""
        return list(self.spec.cameras)

    def infer(self, observation: Mapping[str, Any]) -> np.ndarray:
        """observation: 'state' normalized (14,), plus 'context' (context_dim,), 'task' and 'images'
        ({camera: (H, W, 3) uint8}) when the model's observation spec has them (the task defaults to the
        checkpoint's first task; frames are resized to the spec's image size)."""
        context = observation.get("context")
        obs = encode_observations(self.spec, np.asarray(observation["state"])[None, :],
                                  None if context is None else np.asarray(context)[None, :],
                                  str(observation.get("task") or self.task))
        with self._torch.inference_mode():
            if self.spec.cameras:
                images = prepare_images(self.spec, observation.get("images") or {})
                out = self.model.act(self._torch.from_numpy(obs), None, self._torch.from_numpy(images))
            else:
                out = self._act(self._torch.from_numpy(obs))
        return out[0].numpy().astype(np.float64)


BACKENDS = {"torch": TorchBackend}


def make_backend(kind: str, **params: Any) -> Backend:
    if kind not in BACKENDS:
        raise PolicyError(f"unknown policy backend {kind!r}; choose one of {sorted(BACKENDS)}")
    return BACKENDS[kind](**params)
