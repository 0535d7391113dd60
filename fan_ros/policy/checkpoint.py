"""Policy checkpoints: a folder with `model.safetensors` (weights) and `metadata.json` (everything else).

The metadata carries the fingerprint of the statistics the policy was trained under; the policy node
refuses to act under any other coordinate system. Loading never unpickles anything.
"""

from __future__ import annotations

import json
import math
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..config import DEFAULT_EMBODIMENT
from .errors import CheckpointError
from ..core.jsonio import read_json

__all__ = ["CheckpointMetadata", "save_checkpoint", "load_metadata", "FORMAT"]

FORMAT = "fan_ros/policy@1"
WEIGHTS = "model.safetensors"
METADATA = "metadata.json"


#: Bounds on the sizes a checkpoint's model may declare: far beyond any real policy here, but a metadata.json
#: asking for 1e8 flow integration steps or a 200000-wide layer is refused on load instead of hanging a server.
MODEL_BOUNDS = {"state_dim": (1, 4096), "action_dim": (1, 64), "chunk": (1, 256), "hidden": (1, 8192),
                "layers": (1, 64), "integration_steps": (1, 1000)}
VISION_BOUNDS = {"cameras": (1, 8), "image_size": (8, 512), "features": (1, 1024), "keypoints": (1, 512)}
MODEL_KINDS = ("mlp", "flow")
#: model.observation (features.ObservationSpec): integer sizes within bounds, lists of names, a horizon.
OBSERVATION_BOUNDS = {"state_dim": (1, 4096), "context_dim": (0, 4096), "image_size": (0, 512)}
OBSERVATION_NAMES = ("tasks", "cameras", "objects")


#: The largest safetensors header read (its JSON names each tensor: kilobytes for these models).
MAX_WEIGHTS_HEADER = 16 * 2**20


def _check_model(model: Mapping[str, Any], source: str) -> None:
    if model.get("kind") not in MODEL_KINDS:
        raise CheckpointError(f"{source}: unknown model kind {model.get('kind')!r}; known kinds: {list(MODEL_KINDS)}")
    for bounds, values, where in ((MODEL_BOUNDS, model, "model"), (VISION_BOUNDS, model.get("vision") or {}, "model.vision")):
        if not isinstance(values, Mapping):
            raise CheckpointError(f"{source}: '{where}' must be an object")
        for key, (lo, hi) in bounds.items():
            if key not in values:
                continue
            value = values[key]
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise CheckpointError(f"{source}: {where}.{key} = {value!r} is not an integer in [{lo}, {hi}]")
    _check_observation(model.get("observation"), model.get("state_dim"), source)


def _check_observation(spec: Any, model_state_dim: Any, source: str) -> None:
    """model.observation, what the policy sees: absent (the state alone) or an ObservationSpec's fields, whose
    width (state + context + one-hot tasks) is the model's input width."""
    if not spec:
        return
    if not isinstance(spec, Mapping):
        raise CheckpointError(f"{source}: 'model.observation' must be an object, not {type(spec).__name__}")
    for key, (lo, hi) in OBSERVATION_BOUNDS.items():
        value = spec.get(key, 0 if key != "state_dim" else None)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise CheckpointError(f"{source}: model.observation.{key} = {value!r} is not an integer in [{lo}, {hi}]")
    for key in OBSERVATION_NAMES:
        names = spec.get(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names) or len(set(names)) != len(names):
            raise CheckpointError(f"{source}: model.observation.{key} must be a list of distinct names, not {names!r}")
    if not isinstance(spec.get("context_layout", ""), str):
        raise CheckpointError(f"{source}: model.observation.context_layout must be a string")
    horizon = spec.get("horizon_s", 0.0)
    if isinstance(horizon, bool) or not isinstance(horizon, (int, float)) or not 0 <= horizon <= 3600:
        raise CheckpointError(f"{source}: model.observation.horizon_s = {horizon!r} is not a number of seconds in [0, 3600]")
    width = spec["state_dim"] + spec.get("context_dim", 0) + len(spec.get("tasks", []))
    if width != model_state_dim:
        raise CheckpointError(f"{source}: model.observation describes {width} input features (state "
                              f"{spec['state_dim']} + context {spec.get('context_dim', 0)} + {len(spec.get('tasks', []))} "
                              f"tasks) but model.state_dim is {model_state_dim!r}")


@dataclass(frozen=True)
class CheckpointMetadata:
    fingerprint: str  # sha256:... of the statistics the targets were normalized with
    protocol: str
    model: Mapping[str, Any]  # architecture: kind and sizes
    tasks: tuple[str, ...] = ()
    single_arm: bool = False
    embodiment: str = DEFAULT_EMBODIMENT
    training: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "fingerprint": self.fingerprint, "protocol": self.protocol, "model": dict(self.model),
            "tasks": list(self.tasks), "single_arm": self.single_arm, "embodiment": self.embodiment,
            "training": dict(self.training),
        }

    @classmethod
    def from_json(cls, data: Any, source: str) -> "CheckpointMetadata":
        if not isinstance(data, Mapping) or data.get("format") != FORMAT:
            raise CheckpointError(f"{source}: not a fan_ros policy checkpoint (format {FORMAT!r} expected)")
        for key in ("fingerprint", "protocol", "model"):
            if key not in data:
                raise CheckpointError(f"{source}: '{key}' is missing")
        if not str(data["fingerprint"]).startswith("sha256:"):
            raise CheckpointError(f"{source}: 'fingerprint' must be a sha256:... statistics fingerprint")
        if not isinstance(data["model"], Mapping):
            raise CheckpointError(f"{source}: 'model' must be an object")
        _check_model(data["model"], source)
        tasks, single_arm = data.get("tasks", []), data.get("single_arm", False)
        embodiment, training = data.get("embodiment", DEFAULT_EMBODIMENT), data.get("training", {})
        if not isinstance(data["protocol"], str):
            raise CheckpointError(f"{source}: 'protocol' must be a string, not {data['protocol']!r}")
        if not isinstance(tasks, list) or not all(isinstance(t, str) and t for t in tasks):
            raise CheckpointError(f"{source}: 'tasks' must be a list of task names, not {tasks!r}")
        if not isinstance(single_arm, bool):  # bool("false") is True
            raise CheckpointError(f"{source}: 'single_arm' must be true or false, not {single_arm!r}")
        if not isinstance(embodiment, str) or not embodiment:
            raise CheckpointError(f"{source}: 'embodiment' must be an embodiment name, not {embodiment!r}")
        if not isinstance(training, Mapping):
            raise CheckpointError(f"{source}: 'training' must be an object")
        return cls(str(data["fingerprint"]), data["protocol"], dict(data["model"]), tuple(tasks), single_arm, embodiment,
                   dict(training))


def save_checkpoint(folder: str | os.PathLike[str], tensors: Mapping[str, Any], metadata: CheckpointMetadata) -> Path:
    """Write weights and metadata into a new folder (an existing checkpoint is never overwritten)."""
    from safetensors.torch import save_file

    folder = Path(folder)
    if (folder / METADATA).exists() or (folder / WEIGHTS).exists():
        raise CheckpointError(f"{folder}: holds a checkpoint already; choose a new folder")
    folder.mkdir(parents=True, exist_ok=True)
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(folder / WEIGHTS),
              metadata={"fingerprint": metadata.fingerprint})
    (folder / METADATA).write_text(json.dumps(metadata.to_json(), indent=2) + "\n")
    return folder


def load_metadata(folder: str | os.PathLike[str]) -> CheckpointMetadata:
    path = Path(folder) / METADATA
    data = read_json(path, CheckpointError, missing=f"no such file (is {folder} a checkpoint folder?)")
    return CheckpointMetadata.from_json(data, str(path))


def weights_elements(folder: str | os.PathLike[str]) -> int:
    """How many numbers model.safetensors holds, from its header alone (8 bytes of length, then JSON naming each
    tensor's shape): nothing of the weights is read."""
    path = Path(folder) / WEIGHTS
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file" if not path.exists() else f"{path}: not a regular file")
    with open(path, "rb") as f:
        head = f.read(8)
        (length,) = struct.unpack("<Q", head) if len(head) == 8 else (0,)
        if not 2 <= length <= min(MAX_WEIGHTS_HEADER, os.fstat(f.fileno()).st_size - 8):
            raise CheckpointError(f"{path}: cannot read weights (not a safetensors file: a header of {length} bytes)")
        try:
            header = json.loads(f.read(length))
            return sum(math.prod(int(d) for d in t["shape"]) for k, t in header.items() if k != "__metadata__")
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise CheckpointError(f"{path}: cannot read weights (not a safetensors file: its header: {exc})") from None


def check_model_fits_weights(folder: str | os.PathLike[str], model: Mapping[str, Any]) -> None:
    """Refuse a metadata.json that declares a model larger than its weights before the model is built: sizes
    within their bounds can still ask for 17 GB (hidden 8192, 64 layers) beside 20 kB of weights. The model is
    built on torch's meta device to count its parameters, which allocates nothing."""
    import torch

    from .models import build_model

    held = weights_elements(folder)
    with torch.device("meta"):
        declared = sum(t.numel() for t in build_model(dict(model)).state_dict().values())
    if declared != held:
        raise CheckpointError(f"{Path(folder) / METADATA}: weights do not fit the model in metadata.json: it declares "
                              f"{declared:,} numbers, {Path(folder) / WEIGHTS} holds {held:,} (the checkpoint was "
                              "edited or is not whole)")


def load_tensors(folder: str | os.PathLike[str], expected_fingerprint: str | None = None) -> dict[str, Any]:
    """The weights; with `expected_fingerprint` (metadata.json's), the fingerprint the weights file itself was
    saved with must be the same: editing metadata.json alone does not move a model to other statistics."""
    from safetensors import safe_open
    from safetensors.torch import load_file

    path = Path(folder) / WEIGHTS
    if not path.exists():
        raise CheckpointError(f"{path}: no such file")
    if not path.is_file():
        raise CheckpointError(f"{path}: not a regular file (a directory, device or FIFO); refusing to read it")
    try:
        if expected_fingerprint is not None:
            with safe_open(str(path), framework="pt") as f:
                saved = (f.metadata() or {}).get("fingerprint")
            if saved != expected_fingerprint:
                raise CheckpointError(f"{path}: the weights were saved under statistics {saved or '<none>'} but "
                                      f"metadata.json says {expected_fingerprint}; the checkpoint was edited")
        return load_file(str(path))
    except CheckpointError:
        raise
    except Exception as exc:  # safetensors raises its own error types for damaged files
        raise CheckpointError(f"{path}: cannot read weights ({exc})") from exc
