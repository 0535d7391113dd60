"""A websocket spoken by hand over a plain socket (RFC 6455's opening handshake and frame header), for a probe
that must send what a well-behaved client never would: a header announcing more bytes than the server accepts,
a payload that never comes. The hostile-input tests and the serving load bench use it against `fan_ros serve`;
everything else talks through the websockets library."""

from __future__ import annotations

import base64
import os
import socket
import struct

__all__ = ["binary_frame_header", "close_code", "handshake"]


def handshake(sock: socket.socket, port: int) -> bytes:
    """Open the websocket on a connected `sock`; returns the bytes that came after the server's 101 response
    (the start of its first frame, if any). A server that answers anything else raises ConnectionError."""
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                  f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError("the server closed the connection during the websocket handshake")
        data += chunk
    head, rest = data.split(b"\r\n\r\n", 1)
    if not head.startswith(b"HTTP/1.1 101"):
        raise ConnectionError(f"no websocket: the server answered {head[:80].decode(errors='replace')!r}")
    return rest


def binary_frame_header(length: int) -> bytes:
    """A client's (masked) binary frame header announcing `length` payload bytes, which the caller may or may not
    send."""
    return bytes([0x82, 0x80 | 127]) + struct.pack(">Q", length) + os.urandom(4)


def close_code(sock: socket.socket, buffer: bytes = b"") -> int | None:
    """Read the server's frames (the metadata, then whatever follows; `buffer` holds bytes already read) until a
    close frame and return its status code; None when the connection ends without one or the close frame has no
    code."""
    def fill(n: int) -> bool:
        nonlocal buffer
        while len(buffer) < n:
            chunk = sock.recv(65536)
            if not chunk:
                return False
            buffer += chunk
        return True

    while True:
        if not fill(2):
            return None
        opcode, length = buffer[0] & 0x0F, buffer[1] & 0x7F
        head = 2 + {126: 2, 127: 8}.get(length, 0)
        if not fill(head):
            return None
        if length == 126:
            length = struct.unpack(">H", buffer[2:4])[0]
        elif length == 127:
            length = struct.unpack(">Q", buffer[2:10])[0]
        if not fill(head + length):
            return None
        payload, buffer = buffer[head:head + length], buffer[head + length:]
        if opcode == 0x8:
            return struct.unpack(">H", payload[:2])[0] if len(payload) >= 2 else None
