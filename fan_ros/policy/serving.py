"""`fan_ros serve`: a fan_ros checkpoint behind openpi's websocket protocol, for a robot PC on another machine.

The protocol is openpi's (`openpi.serving.websocket_policy_server`, spoken by `openpi-client`):
- on connect the server sends its metadata, msgpack-packed with openpi_client.msgpack_numpy;
- each request is a packed observation dict (core.wire: `state`, `images`, `prompt`, and `context` for a
  policy that sees context features), each reply the packed dict with an `actions` array (H, 14) and
  `server_timing` {`infer_ms`: the model's own time};
- an error is answered with the traceback as a text frame, then the connection is closed (1011);
- `GET /healthz` answers 200 OK (a plain HTTP request, no websocket).
The metadata carries what the robot checks before acting: `fan_stats_fingerprint` (the checkpoint's),
`fan_action_space` ('delta': a fan_ros model predicts FAN's hybrid actions), `fan_normalization`, `fan_layout`
and `fan_layout_fingerprint`, plus the action horizon and dims, and `fan_context`: for a checkpoint whose
observation has context features (a perception policy: object and tool-centre-point poses, the episode phase),
what each request must carry under `context` (its width, layout, objects in slot order, horizon, frame and the
constants of fan_ros.policy.context.context_row, which builds the row); None when it sees none. A layout of
absolute joint targets (aloha) is refused: a chunk's later steps are deltas to states measured later, which the
server cannot know.

The model runs through `make_backend("torch", checkpoint=...)`, unchanged: `ServedPolicy` converts the wire
(peer layout; normalized or physical) to what the backend takes (FAN-normalized, FAN layout) and back with
core.wire.OpenpiCodec. Inference runs in a worker thread, one request at a time, so `/healthz` stays live.
"""

from __future__ import annotations

import asyncio
import hmac
import http
import threading
import time
import traceback
from typing import Any, Callable

import numpy as np

from ..config import DEFAULT_EMBODIMENT
from ..core.interfaces import PERCEPTION_FRAME
from ..core.layout import PeerLayout
from ..core.stats_file import NormStats
from ..core.wire import CONTEXT_KEY, METADATA_KEYS, NORMALIZATION_MODES, OpenpiCodec
from .backends import make_backend
from .context import CONTEXT_LAYOUT, POSITION_SCALE, WORKSPACE_ORIGIN
from .errors import CheckpointError, PolicyError
from .features import ObservationSpec
from .frames import one_line, unpack_frame

__all__ = ["ServedPolicy", "serve", "is_loopback", "context_metadata"]


def context_metadata(spec: ObservationSpec) -> dict[str, Any] | None:
    """What a client must send under `context` for a policy with this observation spec (None: nothing). The
    row is the one fan_ros.policy.context.context_row builds from perception, as the policy node does; the
    constants let a client without fan_ros build it too."""
    if not spec.context_dim:
        return None
    needs = {"key": CONTEXT_KEY, "dim": spec.context_dim, "layout": spec.context_layout,
             "objects": list(spec.objects), "horizon_s": spec.horizon_s}
    if spec.context_layout == CONTEXT_LAYOUT:  # (an older checkpoint's layout is only named: its constants may differ)
        needs.update({"frame": PERCEPTION_FRAME, "workspace_origin": WORKSPACE_ORIGIN.tolist(),
                      "position_scale": POSITION_SCALE, "builder": "fan_ros.policy.context.context_row"})
    return needs


class ServedPolicy:
    """A checkpoint under one (normalization, layout) agreement; `infer(observation) -> reply dict`."""

    def __init__(self, checkpoint: str, normalization: str, layout: PeerLayout, stats: NormStats | None = None,
                 embodiment: str = DEFAULT_EMBODIMENT) -> None:
        if normalization not in NORMALIZATION_MODES:
            raise PolicyError(f"normalization must be one of {NORMALIZATION_MODES}, not {normalization!r}")
        if layout.action_space != "delta":
            raise PolicyError(f"--layout {layout.name}: its action_space is '{layout.action_space}' (joint targets), but a "
                              "fan_ros checkpoint predicts joint deltas to the state measured when each step runs, "
                              "which only the robot knows; serve it with a delta layout (fan, aloha_delta)")
        self.backend = make_backend("torch", checkpoint=checkpoint)
        meta = self.backend.metadata
        # a model for another robot would be fed this robot's 14 dims (or fail on every request): refuse it here
        if meta.embodiment != embodiment:
            raise CheckpointError(f"checkpoint {checkpoint} was made for the embodiment {meta.embodiment!r}; this server "
                                  f"speaks {embodiment}'s {len(layout.names)} dims")
        dims = {"action_dim": int(meta.model["action_dim"]), "observation state_dim": self.backend.spec.state_dim}
        for what, value in dims.items():
            if value != len(layout.names):
                raise CheckpointError(f"checkpoint {checkpoint}: model {what} is {value}, but {embodiment} has "
                                      f"{len(layout.names)} dims")
        if stats is not None:
            stats.require_fingerprint(meta.fingerprint, f"checkpoint {checkpoint}")
        if stats is None and not (normalization == "node" and layout.is_identity):
            need = "--normalization server" if normalization == "server" else f"layout '{layout.name}' (not the identity)"
            raise CheckpointError(f"{need} needs --stats FILE: the frozen statistics {meta.fingerprint} the model was trained under")
        self.codec = OpenpiCodec(stats, layout, normalization, context_dim=self.backend.spec.context_dim)
        self.checkpoint = str(checkpoint)
        self._lock = threading.Lock()
        self.metadata: dict[str, Any] = {
            METADATA_KEYS["fingerprint"]: meta.fingerprint,
            METADATA_KEYS["normalization"]: normalization,
            METADATA_KEYS["layout"]: layout.name,
            METADATA_KEYS["layout_fingerprint"]: layout.fingerprint,
            METADATA_KEYS["action_space"]: layout.action_space,
            "server": "fan_ros serve",
            "protocol": meta.protocol,
            "tasks": list(meta.tasks),
            "single_arm": meta.single_arm,
            "embodiment": meta.embodiment,
            "action_dim": len(layout.names),
            "action_horizon": int(meta.model.get("chunk", 1)),
            "names": list(layout.names),
            "cameras": [peer for _, peer in layout.cameras],
            "model": dict(meta.model),
            METADATA_KEYS["context"]: context_metadata(self.backend.spec),
        }

    def infer(self, observation: Any) -> dict[str, Any]:
        inputs = self.codec.decode_observation(observation)
        if "task" not in inputs and inputs.get("prompt"):
            inputs["task"] = inputs["prompt"]  # fan_ros models name their task; the prompt carries it
        if self.backend.cameras:  # openpi sends CHW frames; our image encoder takes HWC
            inputs["images"] = {k: np.moveaxis(np.asarray(v), 0, -1) if np.ndim(v) == 3 and np.shape(v)[0] == 3 else v
                                for k, v in inputs["images"].items()}
        with self._lock:
            started = time.perf_counter()
            chunk = self.backend.infer(inputs)
            infer_ms = (time.perf_counter() - started) * 1e3
        reply = self.codec.encode_actions(chunk)
        reply["server_timing"] = {"infer_ms": infer_ms}
        return reply


#: The largest camera frame a client may send (a D435's 640 x 480 RGB), and room for the rest of a request.
MAX_FRAME_BYTES = 640 * 480 * 3
REQUEST_OVERHEAD_BYTES = 1 << 20


def max_request_bytes(policy: "ServedPolicy") -> int:
    """The largest request this policy can need: the state, the prompt and one full-size frame per camera of the
    wire layout; anything larger is refused before it is read into memory."""
    return REQUEST_OVERHEAD_BYTES + len(policy.metadata["cameras"]) * MAX_FRAME_BYTES


def is_loopback(address: Any) -> bool:
    """Whether a peer address ((host, port, ...) or a host) or a listening host is this machine only."""
    import ipaddress

    host = str(address[0] if isinstance(address, tuple) else address).split("%")[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


#: Open policy connections one server takes (a robot holds one, tools a few more): each may hold about three
#: frames of up to max_request_bytes in memory (one arriving, max_queue read ahead), so the cap bounds the
#: server's memory (300 idle clients each holding an unfinished 4.6 MB frame added 1.38 GB; 32 hold at most
#: about 450 MB) while a crowd of idle ones does not lock a robot out at once.
MAX_CONNECTIONS = 32


async def _serve(policy: ServedPolicy, host: str, port: int, ready: Callable[[int], None], stop: asyncio.Event,
                 api_key: str | None = None, timeout_s: float = 10.0, max_connections: int = MAX_CONNECTIONS) -> None:
    import websockets
    import websockets.asyncio.server as ws_server
    from openpi_client import msgpack_numpy

    open_connections = [0]

    def health(connection: Any, request: Any) -> Any:
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if open_connections[0] >= max_connections:
            return connection.respond(http.HTTPStatus.SERVICE_UNAVAILABLE,
                                      f"this server takes {max_connections} connections at a time; all are open\n")
        # a shared key (openpi-client's api_key: "Authorization: Api-Key KEY") is required from other machines
        if api_key and not is_loopback(connection.remote_address):
            given = request.headers.get("Authorization", "").encode("utf-8", "surrogateescape")
            if not hmac.compare_digest(given, f"Api-Key {api_key}".encode()):  # (no timing to learn it from)
                return connection.respond(http.HTTPStatus.UNAUTHORIZED, "missing or wrong Api-Key\n")
        return None

    async def handler(websocket: Any) -> None:
        open_connections[0] += 1
        try:
            await answer(websocket)
        finally:
            open_connections[0] -= 1

    async def answer(websocket: Any) -> None:
        packer = msgpack_numpy.Packer()
        await websocket.send(packer.pack(policy.metadata))
        while True:
            try:
                observation = unpack_frame(await websocket.recv(), "the request", "a msgpack-numpy observation")
                # a request that takes longer than the robot waits is answered with an error (the computation
                # itself cannot be interrupted; the lock makes the next request wait for it)
                reply = await asyncio.wait_for(asyncio.to_thread(policy.infer, observation), timeout_s)
                await websocket.send(packer.pack(reply))
            except websockets.ConnectionClosed:
                return
            except Exception as exc:  # noqa: BLE001 - every failure goes back to the client, as one line
                if isinstance(exc, TimeoutError):
                    exc = TimeoutError(f"inference took longer than {timeout_s:g} s")
                reason = one_line(exc)
                print(f"fan_ros serve: request from {websocket.remote_address} failed: {reason}", flush=True)
                if not isinstance(exc, (ValueError, KeyError, TypeError, TimeoutError)):
                    print(traceback.format_exc(), flush=True)  # unexpected: the details stay in the server's log
                try:
                    await websocket.send(reason)
                    await websocket.close(code=1011, reason=reason[:120])
                except websockets.ConnectionClosed:
                    pass
                return

    # max_queue: frames read ahead per connection (16 by default, each up to max_size): one is all a client
    # that waits for each reply needs
    async with ws_server.serve(handler, host, port, compression=None, max_size=max_request_bytes(policy),
                               max_queue=2, process_request=health) as server:
        bound = next(iter(server.sockets)).getsockname()[1]
        ready(bound)
        await stop.wait()


def serve(policy: ServedPolicy, host: str = "127.0.0.1", port: int = 8000, ready: Callable[[int], None] | None = None,
          api_key: str | None = None, timeout_s: float = 10.0) -> None:
    """Serve until interrupted (SIGINT/SIGTERM end it cleanly)."""
    import signal

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await _serve(policy, host, port, ready or (lambda p: None), stop, api_key, timeout_s)

    asyncio.run(main())
