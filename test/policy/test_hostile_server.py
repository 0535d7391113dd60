"""The policy node's openpi client against a hostile or broken policy server (a real websocket server in the
test, sending what an attacker would): object arrays in the metadata or a reply, an oversized frame, an error
text frame. The client refuses each with a reason and stays alive; nothing reaches the control loop."""

from __future__ import annotations

import threading
import time

import msgpack
import numpy as np
import pytest

from fan_ros.policy.remote import MAX_REPLY_BYTES, OpenpiConnection


def ndarray(data: bytes, dtype: str, shape: list[int]) -> dict:
    """openpi's msgpack-numpy encoding of an array, with whatever the sender claims."""
    return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}


GOOD_METADATA = msgpack.packb({"fan_stats_fingerprint": "", "names": ["x"]})
OBJECT_METADATA = msgpack.packb({"poison": ndarray(b"\x41" * 64, "|O", [8])})
OBJECT_REPLY = msgpack.packb({"actions": ndarray(b"\x41" * 112, "|O", [14])})


@pytest.fixture
def hostile_server(websocket_servers):
    """start(metadata, reply) -> ws://127.0.0.1:PORT of a server sending `metadata` on connect and `reply` to
    every request (bytes, or a str for a text frame)."""

    def start(metadata: bytes, reply: bytes | str) -> str:
        def handler(websocket):
            websocket.send(metadata)
            for _ in websocket:
                websocket.send(reply)

        return websocket_servers(handler)

    return start


def wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def take_reply(conn: OpenpiConnection, timeout: float):
    deadline = time.monotonic() + timeout
    while (reply := conn.take()) is None:
        assert time.monotonic() < deadline, "timed out waiting for the reply"
        time.sleep(0.02)
    return reply


def connection(url: str) -> OpenpiConnection:
    return OpenpiConnection(url, backoff_min_s=0.05, backoff_max_s=0.2, request_timeout_s=2.0).start()


def test_metadata_holding_an_object_array_is_refused_and_the_client_keeps_trying(hostile_server):
    conn = connection(hostile_server(OBJECT_METADATA, b""))
    try:
        wait_for(lambda: conn.failed_attempts >= 2, 20, "two refused connections")
        assert not conn.connected and "dtype object" in conn.last_error and "metadata" in conn.last_error
    finally:
        conn.close()


@pytest.mark.parametrize("reply, says", [
    (OBJECT_REPLY, "dtype object"),
    (b"\x00" * (MAX_REPLY_BYTES + 1), "message too big"),  # read no further than the limit
    (msgpack.packb([1, 2, 3])[:-1], "not a msgpack-numpy action chunk"),
    ("Traceback (most recent call last): ...", "refused the observation"),
])
def test_a_hostile_reply_drops_the_connection_with_its_reason(hostile_server, reply, says):
    conn = connection(hostile_server(GOOD_METADATA, reply))
    try:
        wait_for(lambda: conn.connected, 20, "the connection")
        assert conn.submit(lambda: {"state": np.zeros(14)}, tag=1)
        reply = take_reply(conn, 20)
        assert reply.error and reply.result is None
        assert says in reply.error, reply.error  # (the reason the connection was dropped; it reconnects after)
    finally:
        conn.close()


def test_a_server_that_accepts_and_never_sends_its_metadata_is_away_and_closing_does_not_wait(websocket_servers):
    """issue 27: the client waited for the metadata for ever; its hold reason showed no error."""
    from fan_ros.policy.remote import CONNECT_TIMEOUT_S

    silent = threading.Event()
    url = websocket_servers(lambda websocket: silent.wait(60))  # the handshake completes, then nothing
    conn = connection(url)
    try:
        wait_for(lambda: conn.failed_attempts >= 1, CONNECT_TIMEOUT_S + 20, "the connection attempt to time out")
        assert not conn.connected
        assert conn.last_error == f"cannot connect: PolicyError: no metadata within {CONNECT_TIMEOUT_S:g} s of connecting"
    finally:
        started = time.monotonic()
        conn.close()
        silent.set()
    assert time.monotonic() - started < CONNECT_TIMEOUT_S + 1.0


@pytest.mark.parametrize("reply, says", [
    (msgpack.packb({"actions": [[0.0] * 14, [0.0] * 13]}), "expected a rectangular array of real numbers, got list"),  # (ended the node)
    (msgpack.packb({"actions": "fourteen"}), "expected real numbers"),
    (msgpack.packb({"actions": [[True] * 14]}), "dtype bool"),
])
def test_a_malformed_action_chunk_is_refused_by_the_codec_not_raised_into_the_node(reply, says):
    """A ragged or non-numeric 'actions' reaches OpenpiCodec.decode_actions as a DimensionError (a FanError the
    runtime holds on); numpy's ValueError on a ragged list ended the node."""
    from fan_ros.config import load_embodiment, load_layout
    from fan_ros.core.errors import DimensionError
    from fan_ros.core.stats_file import NormStats
    from fan_ros.core.wire import OpenpiCodec

    from conftest import ROOT

    codec = OpenpiCodec(NormStats.load(ROOT / "config" / "stats" / "sample_calibration.json"),
                        load_layout("fan", load_embodiment()), "node")
    with pytest.raises(DimensionError, match=says):
        codec.decode_actions(msgpack.unpackb(reply))
