#!/usr/bin/env python3
"""Round trip per inference through `fan_ros serve` over loopback, against the model's own forward time.

Starts `fan_ros serve` (a separate process, 127.0.0.1 only) on a small checkpoint, sends N observations in
openpi's ALOHA layout with four 224x224 uint8 images through the real openpi-client, and prints median and p99
of (a) the client's round trip, (b) the server's own `server_timing.infer_ms` (the model's forward inside the
server, same run), (c) the same forward in this process, so (a) - (b) is what the protocol costs.

    python bench/serve_latency.py [-n 300] [--checkpoint DIR]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def small_checkpoint(folder: Path) -> Path:
    import torch

    from fan_ros.core.stats_file import NormStats
    from fan_ros.policy.checkpoint import CheckpointMetadata, save_checkpoint
    from fan_ros.policy.models import build_model

    stats = NormStats.load(ROOT / "config" / "stats" / "sample_calibration.json")
    torch.manual_seed(0)
    try:  # the flow-matching head where the models have it (pi0-like: integration steps per chunk), else the MLP
        model = build_model({"kind": "flow", "state_dim": 14, "action_dim": 14, "chunk": 8})
    except ValueError:
        model = build_model({"kind": "mlp", "state_dim": 14, "action_dim": 14, "chunk": 8})
    save_checkpoint(folder, model.state_dict(), CheckpointMetadata(stats.fingerprint, "FAN", model.config(), ("press_button",), True))
    return folder


def stats_ms(values) -> str:
    arr = np.asarray(values) * 1e3
    return f"median {np.median(arr):7.3f} ms   p99 {np.percentile(arr, 99):7.3f} ms"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-n", type=int, default=300, help="inferences to time (after 20 warm-up ones)")
    parser.add_argument("--checkpoint", help="checkpoint folder (default: a fresh flow-matching policy, chunk 8, random weights)")
    args = parser.parse_args(argv)

    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    from fan_ros.policy.backends import make_backend

    tmp = Path(tempfile.mkdtemp(prefix="serve_bench_"))
    checkpoint = Path(args.checkpoint) if args.checkpoint else small_checkpoint(tmp / "policy")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = open(tmp / "serve.log", "wb")
    server = subprocess.Popen([sys.executable, "-m", "fan_ros.cli.main", "serve", str(checkpoint), "--host", "127.0.0.1",
                               "--port", str(port)], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=1).close()
                break
            except OSError:
                if time.monotonic() > deadline or server.poll() is not None:
                    print((tmp / "serve.log").read_text(), file=sys.stderr)
                    return 1
                time.sleep(0.2)
        client = WebsocketClientPolicy(host=f"ws://127.0.0.1:{port}")
        # a perception policy (`fan_ros train`'s default) takes its context row in every request; zeros time the
        # same forward as real poses would
        needs = client.get_server_metadata().get("fan_context")
        context = {needs["key"]: np.zeros(needs["dim"])} if needs else {}
        rng = np.random.default_rng(0)
        images = {c: rng.integers(0, 256, size=(3, 224, 224), dtype=np.uint8)
                  for c in ("cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist")}
        round_trips, server_forward = [], []
        for i in range(20 + args.n):
            obs = {"state": rng.uniform(-1, 1, 14), "images": images, "prompt": "press_button", **context}
            started = time.perf_counter()
            reply = client.infer(obs)
            elapsed = time.perf_counter() - started
            if i >= 20:
                round_trips.append(elapsed)
                server_forward.append(reply["server_timing"]["infer_ms"] / 1e3)
        backend = make_backend("torch", checkpoint=str(checkpoint))
        local = []
        for i in range(20 + args.n):
            state = rng.uniform(-1, 1, 14)
            started = time.perf_counter()
            backend.infer({"state": state, **context})
            if i >= 20:
                local.append(time.perf_counter() - started)
        payload = sum(v.nbytes for v in images.values())
        print(f"fan_ros serve over loopback, {args.n} inferences, four 224x224x3 uint8 images ({payload / 1e6:.2f} MB/request), "
              f"model {backend.metadata.model['kind']}, chunk {reply['actions'].shape}")
        print(f"  round trip (openpi-client)      {stats_ms(round_trips)}")
        print(f"  model forward inside the server {stats_ms(server_forward)}")
        print(f"  model forward in this process   {stats_ms(local)}")
        print(f"  protocol share of the median round trip: {100 * (1 - np.median(server_forward) / np.median(round_trips)):.0f}%")
    finally:
        os.killpg(server.pid, signal.SIGINT)
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
        log.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
