"""issue 27: a 1 kB metadata.json asked for a 17 GB model (hidden 8192, 64 layers: inside the declared bounds)
and TorchBackend built it before reading the 20 kB of weights. The sizes are now checked against the weights
file's own header first, with nothing of the declared size allocated."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from fan_ros.policy.checkpoint import METADATA, WEIGHTS, check_model_fits_weights, weights_elements
from fan_ros.policy.errors import CheckpointError


def edited(checkpoint, tmp_path, **model_changes):
    folder = tmp_path / "edited"
    shutil.copytree(checkpoint, folder)
    data = json.loads((folder / METADATA).read_text())
    data["model"].update(model_changes)
    (folder / METADATA).write_text(json.dumps(data))
    return folder


def test_a_whole_checkpoint_fits_its_weights(checkpoint):
    data = json.loads((checkpoint / METADATA).read_text())
    check_model_fits_weights(checkpoint, data["model"])
    assert weights_elements(checkpoint) > 0


def test_a_model_far_larger_than_its_weights_is_refused_before_it_is_built(checkpoint, tmp_path):
    folder = edited(checkpoint, tmp_path, hidden=8192, layers=64)
    # in a process whose address space could not hold the declared model (4 GiB: torch itself needs ~1)
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30));"
            "from fan_ros.policy.backends import make_backend;"
            f"make_backend('torch', checkpoint={str(folder)!r})")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode != 0 and "MemoryError" not in done.stderr, done.stderr[-2000:]
    assert f"{folder / METADATA}: weights do not fit the model in metadata.json: it declares" in done.stderr
    assert f"{folder / WEIGHTS} holds" in done.stderr


@pytest.mark.parametrize("header", [b"", b"\xff" * 8, (2**40).to_bytes(8, "little"), (10).to_bytes(8, "little") + b"not json!!"])
def test_a_weights_file_whose_header_lies_is_refused_by_name(tmp_path, header):
    (tmp_path / WEIGHTS).write_bytes(header)
    with pytest.raises(CheckpointError, match=f"{tmp_path / WEIGHTS}: cannot read weights \\(not a safetensors file"):
        weights_elements(tmp_path)
