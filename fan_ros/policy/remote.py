"""Policies the policy node runs without blocking its control loop: a model served over openpi's websocket
protocol (`RemotePolicy`, on the real `openpi-client` library), and the in-process torch backend behind the
same interface (`LocalPolicy`).

The node's side of the interface, called from its control loop only:
    refusal()                      '' when the policy may act, else why it must not (the node holds)
    request(state, images, tick, context)   ask for a chunk for the observation of this tick (with its context row
                                   when the server's policy sees context features); never blocks on the network
    take()                         a chunk that arrived since ((H, 14), tick of its observation): FAN-normalized,
                                   or physical joint targets when `absolute_targets` (the layout's action_space)
    pending                        a request is in flight
    absolute_targets               take() gives joint targets, made deltas against each tick's measured state
    status()                       values for the node's diagnostics

`OpenpiConnection` owns one `openpi_client.websocket_client_policy.WebsocketClientPolicy` (whose frames it reads
through fan_ros.policy.frames, with a size limit) in a background thread: it connects (the server sends its metadata first), sends at most one observation at a time, and when
the server is away (refused, killed, an error text frame, no reply within `request_timeout_s`) drops the
connection and reconnects with exponential backoff. While it is not connected the node holds.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from ..core.layout import PeerLayout
from ..core.stats_file import NormStats
from ..core.wire import CONTEXT_KEY, METADATA_KEYS, NORMALIZATION_MODES, OpenpiCodec, check_server_metadata
from .context import CONTEXT_DIM, CONTEXT_LAYOUT
from .errors import PolicyError
from .frames import unpack_frame

__all__ = ["OpenpiConnection", "RemotePolicy", "LocalPolicy", "Reply"]


@dataclass(frozen=True)
class Reply:
    tag: Any
    result: Any = None
    error: str = ""
    round_trip_s: float = 0.0


#: How long connecting (the handshake, then the server's metadata) may take before the server counts as away.
CONNECT_TIMEOUT_S = 5.0

#: The largest frame a policy server may send (metadata or an action chunk: kilobytes); anything larger drops the
#: connection instead of being read into memory.
MAX_REPLY_BYTES = 16 * 2**20


def _checked_client_class():
    """openpi's WebsocketClientPolicy (the real client: its handshake, headers and packing) reading the server's
    frames through fan_ros.policy.frames (no object arrays, which would crash the node) with a frame size limit
    (openpi-client 0.1.2 reads frames of any size)."""
    global _CheckedClient
    if _CheckedClient is None:
        import websockets.sync.client
        from openpi_client.websocket_client_policy import WebsocketClientPolicy

        class CheckedClient(WebsocketClientPolicy):
            def _wait_for_server(self):
                headers = {"Authorization": f"Api-Key {self._api_key}"} if self._api_key else None
                conn = websockets.sync.client.connect(self._uri, compression=None, max_size=MAX_REPLY_BYTES,
                                                      additional_headers=headers, open_timeout=CONNECT_TIMEOUT_S)
                try:  # a server that accepts and never sends its metadata is away, not waited on for ever
                    first = conn.recv(timeout=CONNECT_TIMEOUT_S)
                except TimeoutError:
                    conn.close()
                    raise PolicyError(f"no metadata within {CONNECT_TIMEOUT_S:g} s of connecting") from None
                return conn, unpack_frame(first, "the server's metadata", "msgpack-numpy metadata")

            def infer(self, obs):
                self._ws.send(self._packer.pack(obs))
                reply = self._ws.recv()
                if isinstance(reply, str):  # openpi's servers send an error as a text frame
                    raise PolicyError(f"the policy server refused the observation: {' '.join(reply.split())[:300]}")
                return unpack_frame(reply, "the server's reply", "a msgpack-numpy action chunk")

        _CheckedClient = CheckedClient
    return _CheckedClient


_CheckedClient = None


class OpenpiConnection:
    """A background thread around openpi's WebsocketClientPolicy, with reconnects and backoff."""

    def __init__(self, url: str, *, backoff_min_s: float = 0.25, backoff_max_s: float = 5.0,
                 request_timeout_s: float = 2.0, log: Callable[[str], None] | None = None,
                 api_key: str | None = None) -> None:
        if not url.startswith(("ws://", "wss://")):
            raise PolicyError(f"server_url must start with ws:// or wss://, got {url!r}")
        if not 0 < backoff_min_s <= backoff_max_s or request_timeout_s <= 0:
            raise PolicyError("reconnect backoff needs 0 < min <= max, and the request timeout must be > 0")
        self.url = url
        self.api_key = api_key or None  # `fan_ros serve --api-key` (openpi's "Authorization: Api-Key" header)
        self.backoff_min_s, self.backoff_max_s = backoff_min_s, backoff_max_s
        self.request_timeout_s = request_timeout_s
        self._log = log or (lambda message: None)
        self._lock = threading.Condition()
        self._stop = threading.Event()
        self._client = None
        self._metadata: Any = None
        self._request: tuple[Callable[[], dict], Any] | None = None
        self._in_flight_since: float | None = None
        self._reply: Reply | None = None
        self._drop_requested = ""
        self.connections = 0
        self.failed_attempts = 0
        self.last_error = ""
        self.round_trips: deque[float] = deque(maxlen=300)
        self._thread = threading.Thread(target=self._run, name=f"openpi {url}", daemon=True)

    def start(self) -> "OpenpiConnection":
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            self._lock.notify_all()
        self._abort()
        self._thread.join(timeout=5.0)

    # -- the caller's side (non-blocking) -------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._client is not None

    @property
    def metadata(self) -> Any:
        with self._lock:
            return self._metadata if self._client is not None else None

    @property
    def pending(self) -> bool:
        with self._lock:
            return self._request is not None or self._in_flight_since is not None

    def in_flight_for(self) -> float:
        since = self._in_flight_since
        return 0.0 if since is None else time.monotonic() - since

    def submit(self, build: Callable[[], dict], tag: Any) -> bool:
        """Queue one observation (built in the background thread by `build`); False when busy or away."""
        with self._lock:
            if self._client is None or self._request is not None or self._in_flight_since is not None:
                return False
            self._request = (build, tag)
            self._lock.notify_all()
            return True

    def take(self) -> Reply | None:
        with self._lock:
            reply, self._reply = self._reply, None
        return reply

    def drop(self, reason: str) -> None:
        """Close the connection (e.g. a refused server) and connect again after the longest backoff, so a
        server that was replaced or restarted is seen; the thread does it, never the caller."""
        with self._lock:
            if self._client is not None and not self._drop_requested:
                self._drop_requested = reason
                self._lock.notify_all()

    def check_timeout(self) -> bool:
        """Drop a connection whose reply is overdue (the thread then reconnects); True when it did."""
        if self.in_flight_for() > self.request_timeout_s:
            self.last_error = f"no reply within {self.request_timeout_s:g} s"
            self._abort()
            return True
        return False

    # -- the background thread ------------------------------------------------------------------------------
    def _abort(self) -> None:
        client = self._client
        ws = getattr(client, "_ws", None)  # the client's websocket (openpi-client 0.1.2 keeps it there)
        if ws is not None:
            try:
                ws.close()
            except Exception:  # noqa: BLE001 - closing a broken socket may fail; it is being dropped anyway
                pass

    def _drop(self, error: str) -> None:
        self._abort()
        with self._lock:
            self._client = None
            self._metadata = None
            self._in_flight_since = None
            self.last_error = error
        self._log(f"policy server {self.url}: {error}")

    def _connect(self) -> bool:
        try:
            # connects; the server's metadata arrives first
            client = _checked_client_class()(host=self.url, api_key=self.api_key)
            metadata = client.get_server_metadata()
        except Exception as exc:  # noqa: BLE001 - refused, reset, bad handshake, bad metadata: all "away"
            self.failed_attempts += 1
            self.last_error = f"cannot connect: {type(exc).__name__}: {exc}"
            return False
        with self._lock:
            self._client, self._metadata = client, metadata
            self.connections += 1
            self.last_error = ""
        self._log(f"connected to policy server {self.url} (connection {self.connections})")
        return True

    def _run(self) -> None:
        delay = self.backoff_min_s
        while not self._stop.is_set():
            if self._client is None:
                if self._connect():
                    delay = self.backoff_min_s
                else:
                    self._stop.wait(delay)
                    delay = min(2.0 * delay, self.backoff_max_s)
                continue
            with self._lock:
                if self._request is None and not self._drop_requested:
                    self._lock.wait(timeout=0.1)
                reason, self._drop_requested = self._drop_requested, ""
            if reason:
                self._drop(reason)
                self._stop.wait(self.backoff_max_s)
                continue
            with self._lock:
                if self._request is None:
                    continue
                (build, tag), self._request = self._request, None
                self._in_flight_since = started = time.monotonic()
                client = self._client
            try:
                observation = build()
            except Exception as exc:  # noqa: BLE001 - a bad observation is the caller's error, not the server's
                with self._lock:
                    self._in_flight_since = None
                    self._reply = Reply(tag, error=f"observation: {type(exc).__name__}: {exc}")
                continue
            try:
                result = client.infer(observation)
            except Exception as exc:  # noqa: BLE001 - connection closed, error text frame, decode error
                message = str(exc).strip().splitlines()
                self._drop(f"{type(exc).__name__}: {message[-1] if message else ''}".rstrip(": "))
                with self._lock:
                    self._reply = Reply(tag, error=self.last_error)
                continue
            elapsed = time.monotonic() - started
            with self._lock:
                self._in_flight_since = None
                self.round_trips.append(elapsed)
                self._reply = Reply(tag, result=result, round_trip_s=elapsed)


class RemotePolicy:
    """A model behind openpi's protocol, under the frozen statistics and an explicit layout and normalization.

    A server whose policy sees context features says so in its metadata (`fan_context`: width, layout, objects,
    horizon); this node then sends the row it builds from perception (`perceived`, a
    fan_ros.policy.context.PerceivedContext) with each request under `context`, and refuses to act when it has
    no perception or builds another row (other layout, objects in another slot order, another horizon)."""

    kind = "openpi"

    def __init__(self, url: str, layout: PeerLayout, normalization: str, *, prompt: str = "",
                 log: Callable[[str], None] | None = None, perceived: Any = None, **connection: Any) -> None:
        self.layout = layout
        self.absolute_targets = layout.action_space == "absolute"
        if self.absolute_targets and normalization != "server":
            raise PolicyError(f"layout '{layout.name}' has action_space 'absolute' (an openpi server replying joint "
                              "targets): it needs normalization 'server'")
        self.normalization = normalization
        self.prompt = prompt
        self.perceived = perceived
        self.context_dim = 0  # the width of the context row the connected server's policy needs (0: none)
        self.codec: OpenpiCodec | None = None
        if normalization not in NORMALIZATION_MODES:
            raise PolicyError(f"normalization must be one of {NORMALIZATION_MODES}, not {normalization!r}")
        self.connection = OpenpiConnection(url, log=log, **connection).start()
        self.last_error = ""
        self.refused = ""
        self.errors = 0

    @property
    def cameras(self) -> list[str]:
        return [ours for ours, _ in self.layout.cameras]

    @property
    def pending(self) -> bool:
        return self.connection.pending

    @property
    def server_fingerprint(self) -> str:
        metadata = self.connection.metadata
        return str(metadata.get("fan_stats_fingerprint", "")) if isinstance(metadata, Mapping) else ""

    @property
    def single_arm(self) -> bool | None:
        metadata = self.connection.metadata
        value = metadata.get("single_arm") if isinstance(metadata, Mapping) else None
        return None if value is None else bool(value)

    def set_stats(self, stats: NormStats) -> None:
        self.codec = OpenpiCodec(stats, self.layout, self.normalization)

    def refusal(self) -> str:
        if self.codec is None:
            return "no statistics"
        self.connection.check_timeout()
        metadata = self.connection.metadata
        if metadata is None:
            if self.refused and self.connection.last_error == self.refused:
                return f"refusing to act: policy server {self.connection.url}: {self.refused} (will connect again to check)"
            error = f"; last error: {self.connection.last_error}" if self.connection.last_error else ""
            return (f"policy server {self.connection.url} not connected (reconnecting with backoff, "
                    f"{self.connection.failed_attempts} failed attempts{error})")
        problem = check_server_metadata(metadata, stats_fingerprint=self.codec.fingerprint or "",
                                        normalization=self.normalization, layout=self.layout)
        problem = problem or self._context_problem(metadata.get(METADATA_KEYS["context"]))
        self.refused = problem
        if problem:
            self.connection.drop(problem)
            return f"refusing to act: policy server {self.connection.url}: {problem}"
        return ""

    def _context_problem(self, needs: Any) -> str:
        """'' when this node can send the context the server's metadata `fan_context` asks for (or it asks for
        none), else why not; remembers the row's width for `request`."""
        key = METADATA_KEYS["context"]
        self.context_dim = 0
        if not needs:
            return ""
        if not isinstance(needs, Mapping) or not isinstance(needs.get("dim"), int) or needs["dim"] <= 0:
            shown = " ".join(repr(needs).split())[:120]
            return f"server metadata '{key}' is not a mapping with a positive integer 'dim': {shown}"
        dim, layout = needs["dim"], needs.get("layout", "")
        objects, horizon_s = list(needs.get("objects") or []), float(needs.get("horizon_s") or 0.0)
        if self.perceived is None:
            return (f"the server's policy needs {dim} context features under '{needs.get('key', CONTEXT_KEY)}' (tcp and "
                    f"object poses {objects}, the phase over {horizon_s:g} s: metadata '{key}') but this node sends "
                    "none: set parameters perception_objects and horizon_s so it subscribes to perception")
        if needs.get("key", CONTEXT_KEY) != CONTEXT_KEY:
            return f"server metadata '{key}' asks for the context under {needs.get('key')!r}; this node sends '{CONTEXT_KEY}'"
        if dim != CONTEXT_DIM or layout != CONTEXT_LAYOUT:
            return (f"the server's policy sees {dim} context features laid out as {layout!r}; this node builds "
                    f"{CONTEXT_DIM} laid out as {CONTEXT_LAYOUT!r}")
        if objects and objects != list(self.perceived.objects):
            return (f"the server's policy sees the objects {objects} in this slot order, but parameter "
                    f"perception_objects is {list(self.perceived.objects)}")
        if horizon_s and abs(horizon_s - self.perceived.horizon_s) > 1e-6:
            return (f"the server's policy counts the episode phase over {horizon_s:g} s, but parameter horizon_s is "
                    f"{self.perceived.horizon_s:g} s")
        self.context_dim = dim
        return ""

    def request(self, state: np.ndarray, images: Mapping[str, np.ndarray], tick: int,
                context: np.ndarray | None = None) -> bool:
        """Queue this tick's observation; `context` (its context row) goes with it when the server's policy sees
        context features (refusal() has checked this node builds the row it expects), else it stays here."""
        codec, prompt, size = self.codec, self.prompt, self.layout.image_size
        if codec is None:
            return False
        if self.context_dim and context is None:
            return False  # (refusal() holds the node before: it has no perception)
        sent_context = context if self.context_dim else None

        def build() -> dict:
            frames = images
            if size is not None:
                from openpi_client.image_tools import resize_with_pad

                frames = {k: resize_with_pad(v, size[0], size[1]) for k, v in images.items()}
            return codec.encode_observation(state, frames, prompt, context=sent_context)

        return self.connection.submit(build, tick)

    def take(self) -> tuple[np.ndarray, int] | None:
        reply = self.connection.take()
        if reply is None:
            return None
        if reply.error:
            self.errors += 1
            self.last_error = reply.error
            return None
        assert self.codec is not None
        try:
            return self.codec.decode_actions(reply.result), reply.tag
        except Exception as exc:  # noqa: BLE001 - a malformed reply is held on like a NaN output
            self.errors += 1
            self.last_error = f"bad reply: {exc}"
            raise

    def status(self) -> dict[str, Any]:
        rtt = np.array(self.connection.round_trips) * 1e3 if self.connection.round_trips else np.zeros(1)
        return {
            "backend": "openpi", "server": self.connection.url, "server_connected": self.connection.connected,
            "server_connections": self.connection.connections, "server_failed_attempts": self.connection.failed_attempts,
            "server_fingerprint": self.server_fingerprint, "server_last_error": self.connection.last_error,
            "request_errors": self.errors, "normalization": self.normalization, "layout": self.layout.name,
            "action_space": self.layout.action_space, "server_context_dim": self.context_dim,
            "round_trip_ms_median": f"{np.median(rtt):.3f}", "round_trip_ms_p99": f"{np.percentile(rtt, 99):.3f}",
        }

    def close(self) -> None:
        self.connection.close()


class LocalPolicy:
    """A fan_ros backend in this process (torch): `request` computes at once, `take` hands it over."""

    kind = "torch"
    pending = False
    absolute_targets = False  # fan_ros models predict FAN's hybrid actions

    def __init__(self, backend: Any) -> None:
        self.backend = backend
        self.cameras: list[str] = list(getattr(backend, "cameras", []))  # the node keeps these fresh and passes them
        self.pipeline_normalize: Callable[[np.ndarray], np.ndarray] | None = None
        self._ready: tuple[np.ndarray, int] | None = None

    @property
    def server_fingerprint(self) -> str:
        return self.backend.metadata.fingerprint

    def set_stats(self, stats: NormStats) -> None:
        self.pipeline_normalize = stats.normalizer("state", warn=False).normalize

    def refusal(self) -> str:
        return "" if self.pipeline_normalize is not None else "no statistics"

    def request(self, state: np.ndarray, images: Mapping[str, np.ndarray], tick: int,
                context: np.ndarray | None = None) -> bool:
        assert self.pipeline_normalize is not None
        observation: dict[str, Any] = {"state": self.pipeline_normalize(state)}
        if self.cameras:
            observation["images"] = images
        if context is not None:
            observation["context"] = context
        self._ready = (np.asarray(self.backend.infer(observation), dtype=np.float64), tick)
        return True

    def take(self) -> tuple[np.ndarray, int] | None:
        ready, self._ready = self._ready, None
        return ready

    def status(self) -> dict[str, Any]:
        return {"backend": "torch"}

    def close(self) -> None:
        pass
