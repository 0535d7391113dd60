#!/usr/bin/env python3
"""`fan_ros serve` under hostile load: do well-behaved robots still get their replies in time?

Starts `fan_ros serve` (a separate process, 127.0.0.1 only) on the demo policy (tools/make_demo_policy.py) and
runs two phases of the same length in one run:
1. `--clients` well-behaved robots alone: the real openpi-client, each asking for an action chunk at `--rate`
   Hz with the state and the four 224x224 camera frames the fan layout names (what the policy node sends);
2. the same robots plus hostile clients: `--oversized` ones announcing 400 MB frames and streaming payload until
   the server closes the connection, `--just-over` ones sending whole frames one byte over the server's limit,
   and `--malformed` ones sending garbage (random bytes, text frames, object-dtype arrays, lying shapes,
   100,000-deep nesting, 13-D and NaN states), each reconnecting as soon as it is refused.
It prints, per phase, the robots' median, p99 and slowest round trip against the policy node's request
timeout (a reply later than that makes the node hold and reconnect), the server's peak RSS (VmHWM), and the
counts of refused frames by kind (1009 = too big, read no further; an error text frame and 1011 = malformed).

    python bench/serve_load.py [--seconds 20] [--clients 4] [--rate 10] [--oversized 4] [--just-over 2]
        [--malformed 4] [--checkpoint DIR | --steps 300] [--out bench/results/serve_load]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fan_ros.policy.rawsocket import binary_frame_header, close_code, handshake  # noqa: E402 (after the path)

CAMERAS = ("cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist")


def request_timeout_s() -> float:
    """The policy node's request_timeout_s default (backend openpi)."""
    from fan_ros.policy.parameters import POLICY_PARAMETERS

    return float(next(p.default for p in POLICY_PARAMETERS if p.name == "request_timeout_s"))


def rss_kib(pid: int, field: str) -> int:
    """VmRSS (now) or VmHWM (peak) of a process, in KiB."""
    text = Path(f"/proc/{pid}/status").read_text()
    return int(re.search(rf"^{field}:\s+(\d+) kB", text, re.M).group(1))


def cpu_s(pid: int) -> float:
    """User + system CPU seconds a process has used."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Server:
    def __init__(self, checkpoint: Path, log: Path) -> None:
        self.log_path = log
        self.log = open(log, "wb")
        self.proc = subprocess.Popen([sys.executable, "-m", "fan_ros.cli.main", "serve", str(checkpoint), "--host",
                                      "127.0.0.1", "--port", "0"], cwd=ROOT, stdout=self.log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        deadline = time.monotonic() + 120
        while True:
            found = re.search(r" on ws://127\.0\.0\.1:(\d+) ", log.read_text(errors="replace"))
            if found:
                self.port = int(found.group(1))
                return
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"fan_ros serve did not start:\n{log.read_text(errors='replace')[-3000:]}")
            time.sleep(0.1)

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def stop(self) -> int:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.log.close()
        return self.proc.returncode


class Counts:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.by_kind: dict[str, int] = {}

    def add(self, kind: str) -> None:
        with self.lock:
            self.by_kind[kind] = self.by_kind.get(kind, 0) + 1


def robot(url: str, rate_hz: float, stop: threading.Event, latencies: list, errors: Counts, seed: int) -> None:
    """A well-behaved robot: openpi-client, one request per period, the state and four 224x224 frames."""
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    rng = np.random.default_rng(seed)
    images = {c: rng.integers(0, 256, size=(3, 224, 224), dtype=np.uint8) for c in CAMERAS}
    client = WebsocketClientPolicy(host=url)
    period = 1.0 / rate_hz
    next_at = time.monotonic()
    while not stop.is_set():
        started = time.perf_counter()
        try:
            reply = client.infer({"state": rng.uniform(-0.9, 0.9, 14), "images": images, "prompt": "press_button"})
            assert reply["actions"].shape[1] == 14
            latencies.append(time.perf_counter() - started)
        except Exception as exc:  # noqa: BLE001 - a robot's failed request is a figure, not a crash of the bench
            errors.add(type(exc).__name__)
            client = WebsocketClientPolicy(host=url)
        next_at += period
        time.sleep(max(0.0, next_at - time.monotonic()))


def oversized(port: int, stop: threading.Event, counts: Counts, announce: int = 400 * 2**20) -> None:
    """Announce a 400 MB frame and stream its payload 1 MiB at a time until the server closes the connection."""
    block = os.urandom(1 << 20)
    while not stop.is_set():
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
                rest = handshake(sock, port)
                sock.sendall(binary_frame_header(announce))
                sent = 0
                sock.settimeout(0.05)
                while sent < announce and not stop.is_set():
                    try:
                        sent += sock.send(block)
                    except (socket.timeout, BlockingIOError):
                        pass
                    except (BrokenPipeError, ConnectionResetError):
                        break
                    try:  # has the server answered (its metadata, then a close frame)?
                        data = sock.recv(65536, socket.MSG_PEEK)
                        if not data or b"\x88" in data:
                            break
                    except (socket.timeout, BlockingIOError):
                        continue
                    except ConnectionResetError:
                        break
                sock.settimeout(10)
                code = _safe_close_code(sock, rest)
                counts.add("oversized 400 MB: 1009 too big" if code == 1009 else f"oversized 400 MB: closed {code}")
                with counts.lock:
                    counts.by_kind["oversized 400 MB: MiB sent in all before the refusals"] = (
                        counts.by_kind.get("oversized 400 MB: MiB sent in all before the refusals", 0) + sent // (1 << 20))
        except OSError:
            counts.add("oversized 400 MB: reset")


def _safe_close_code(sock: socket.socket, rest: bytes) -> int | None:
    try:
        return close_code(sock, rest)
    except OSError:
        return None


def just_over(url: str, limit: int, stop: threading.Event, counts: Counts) -> None:
    """Whole frames of limit + 1 bytes through a real websocket client."""
    import websockets
    import websockets.sync.client as ws

    frame = os.urandom(limit + 1)
    while not stop.is_set():
        try:
            with ws.connect(url, max_size=None, open_timeout=10) as conn:
                conn.recv(timeout=10)
                conn.send(frame)
                conn.recv(timeout=10)
                counts.add("limit + 1 B: answered (should not be)")
        except websockets.ConnectionClosed as closed:
            code = closed.rcvd.code if closed.rcvd else None
            counts.add("limit + 1 B: 1009 too big" if code == 1009 else f"limit + 1 B: closed {code}")
        except OSError:
            counts.add("limit + 1 B: reset")


def malformed_frames() -> list[tuple[str, object]]:
    from openpi_client import msgpack_numpy

    def nd(data: bytes, dtype: object, shape: list) -> dict:
        return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}

    return [
        ("random bytes", os.urandom(4096)),
        ("text frame", "not msgpack"),
        ("object-dtype array", msgpack_numpy.packb({"state": nd(b"\x41" * 112, "|O", [14])})),
        ("shape lies", msgpack_numpy.packb({"state": nd(bytes(8), "<f8", [1 << 40])})),
        ("nested 100,000 deep", b"\x91" * 100_000 + b"\xc0"),
        ("13-D state", msgpack_numpy.packb({"state": np.zeros(13)})),
        ("NaN state", msgpack_numpy.packb({"state": np.full(14, np.nan)})),
    ]


def malformed(url: str, stop: threading.Event, counts: Counts, seed: int) -> None:
    import websockets
    import websockets.sync.client as ws

    frames = malformed_frames()
    i = seed
    while not stop.is_set():
        kind, frame = frames[i % len(frames)]
        i += 1
        try:
            with ws.connect(url, max_size=None, open_timeout=10) as conn:
                conn.recv(timeout=10)
                conn.send(frame)
                reply = conn.recv(timeout=10)
                ok = isinstance(reply, str) and reply.startswith("error: ") and "\n" not in reply
                counts.add(f"malformed ({kind}): " + ("error frame" if ok else "answered (should not be)"))
                try:
                    conn.recv(timeout=10)
                except websockets.ConnectionClosed as closed:
                    if closed.rcvd is None or closed.rcvd.code != 1011:
                        counts.add(f"malformed ({kind}): closed {closed.rcvd.code if closed.rcvd else None}")
        except websockets.ConnectionClosed as closed:
            counts.add(f"malformed ({kind}): closed {closed.rcvd.code if closed.rcvd else None} before a reply")
        except OSError:
            counts.add(f"malformed ({kind}): reset")


def phase(server: Server, args, hostile: bool, limit: int) -> dict:
    stop = threading.Event()
    latencies: list[list[float]] = [[] for _ in range(args.clients)]
    errors, refused = Counts(), Counts()
    threads = [threading.Thread(target=robot, args=(server.url, args.rate, stop, latencies[i], errors, i), daemon=True)
               for i in range(args.clients)]
    if hostile:
        threads += [threading.Thread(target=oversized, args=(server.port, stop, refused), daemon=True)
                    for _ in range(args.oversized)]
        threads += [threading.Thread(target=just_over, args=(server.url, limit, stop, refused), daemon=True)
                    for _ in range(args.just_over)]
        threads += [threading.Thread(target=malformed, args=(server.url, stop, refused, i), daemon=True)
                    for i in range(args.malformed)]
    rss_max = 0
    cpu_before, own_before = cpu_s(server.proc.pid), time.process_time()
    started = time.monotonic()
    for t in threads:
        t.start()
    while time.monotonic() - started < args.seconds:
        rss_max = max(rss_max, rss_kib(server.proc.pid, "VmRSS"))
        time.sleep(0.05)
    stop.set()
    for t in threads:
        t.join(timeout=30)
    elapsed = time.monotonic() - started
    server_cpu, own_cpu = cpu_s(server.proc.pid) - cpu_before, time.process_time() - own_before
    flat = np.array([x for per in latencies for x in per]) * 1e3
    return {
        "hostile": hostile, "seconds": args.seconds, "requests": int(flat.size),
        "median_ms": float(np.median(flat)) if flat.size else None,
        "p99_ms": float(np.percentile(flat, 99)) if flat.size else None,
        "max_ms": float(flat.max()) if flat.size else None,
        "per_robot_requests": [len(per) for per in latencies],
        "robot_errors": dict(errors.by_kind),
        "refused": dict(sorted(refused.by_kind.items())),
        "rss_max_sampled_mib": rss_max / 1024,
        "peak_rss_mib": rss_kib(server.proc.pid, "VmHWM") / 1024,
        "server_alive": server.proc.poll() is None,
        "server_cpu_share": server_cpu / elapsed, "clients_cpu_share": own_cpu / elapsed,
    }


def fmt(value: float | None, unit: str = "ms") -> str:
    return "-" if value is None else f"{value:8.1f} {unit}"


def report(result: dict) -> str:
    alone, attacked = result["phases"]
    timeout_ms = result["request_timeout_s"] * 1e3
    lines = [
        f"fan_ros serve under load: {result['checkpoint_kind']} checkpoint (chunk {result['chunk']}), {result['clients']} "
        f"robots at {result['rate_hz']:g} Hz with four 224x224x3 frames ({result['request_mb']:.2f} MB/request), "
        f"{result['seconds']:g} s per phase, frame limit {result['frame_limit_bytes'] / 1e6:.2f} MB",
        f"hostile clients in phase 2: {result['oversized']} announcing 400 MB frames, {result['just_over']} sending "
        f"limit + 1 B frames, {result['malformed']} sending malformed frames (each reconnecting when refused)",
        "",
        f"{'':34}{'robots alone':>16}{'with hostile clients':>24}",
        f"{'requests answered':34}{alone['requests']:>16}{attacked['requests']:>24}",
        f"{'median round trip':34}{fmt(alone['median_ms']):>16}{fmt(attacked['median_ms']):>24}",
        f"{'p99 round trip':34}{fmt(alone['p99_ms']):>16}{fmt(attacked['p99_ms']):>24}",
        f"{'slowest round trip':34}{fmt(alone['max_ms']):>16}{fmt(attacked['max_ms']):>24}",
        f"{'p99 / request timeout (' + format(timeout_ms, '.0f') + ' ms)':34}"
        f"{100 * (alone['p99_ms'] or 0) / timeout_ms:>15.2f}%{100 * (attacked['p99_ms'] or 0) / timeout_ms:>23.2f}%",
        f"{'failed robot requests':34}{sum(alone['robot_errors'].values()):>16}{sum(attacked['robot_errors'].values()):>24}",
        f"{'server CPU (cores busy)':34}{alone['server_cpu_share']:>16.2f}{attacked['server_cpu_share']:>24.2f}",
        f"{'clients CPU, this process':34}{alone['clients_cpu_share']:>16.2f}{attacked['clients_cpu_share']:>24.2f}",
        f"{'server peak RSS (VmHWM)':34}{fmt(alone['peak_rss_mib'], 'MiB'):>16}{fmt(attacked['peak_rss_mib'], 'MiB'):>24}",
        "",
        f"p99 with hostile clients / p99 alone: {(attacked['p99_ms'] or 0) / (alone['p99_ms'] or 1):.2f}x; "
        f"peak RSS grew {attacked['peak_rss_mib'] - alone['peak_rss_mib']:+.1f} MiB under attack",
        "refused frames (phase 2):",
    ]
    lines += [f"  {kind}: {count}" for kind, count in attacked["refused"].items()]
    lines.append(f"server alive after both phases: {attacked['server_alive']}; exit on SIGTERM: {result['server_exit']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each phase")
    parser.add_argument("--clients", type=int, default=4, help="well-behaved robots")
    parser.add_argument("--rate", type=float, default=10.0, help="requests per second per robot")
    parser.add_argument("--oversized", type=int, default=4, help="clients announcing 400 MB frames")
    parser.add_argument("--just-over", type=int, default=2, help="clients sending frames one byte over the limit")
    parser.add_argument("--malformed", type=int, default=4, help="clients sending malformed frames")
    parser.add_argument("--checkpoint", help="checkpoint folder (default: tools/make_demo_policy.py --steps STEPS)")
    parser.add_argument("--steps", type=int, default=300, help="training steps of the demo policy made when no --checkpoint")
    parser.add_argument("--out", help="also write results.json and results.md into this folder")
    args = parser.parse_args(argv)

    from fan_ros.policy.serving import MAX_FRAME_BYTES, REQUEST_OVERHEAD_BYTES

    tmp = Path(tempfile.mkdtemp(prefix="serve_load_"))
    checkpoint = Path(args.checkpoint) if args.checkpoint else tmp / "press_button"
    if not args.checkpoint:
        made = subprocess.run([sys.executable, str(ROOT / "tools" / "make_demo_policy.py"), "-o", str(checkpoint),
                               "--steps", str(args.steps), "--single-arm"], cwd=ROOT, capture_output=True, text=True)
        if made.returncode:
            print(made.stderr, file=sys.stderr)
            return 1
    meta = json.loads((checkpoint / "metadata.json").read_text())
    limit = REQUEST_OVERHEAD_BYTES + len(CAMERAS) * MAX_FRAME_BYTES  # the fan layout's four cameras
    server = Server(checkpoint, tmp / "serve.log")
    try:
        phases = [phase(server, args, False, limit), phase(server, args, True, limit)]
    finally:
        exit_code = server.stop()
    log = server.log_path.read_text(errors="replace")
    result = {
        "format": "fan_ros/serve_load@1",
        "command": "python bench/serve_load.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "date": _dt.date.today().isoformat(), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "checkpoint_kind": meta["model"]["kind"], "chunk": meta["model"].get("chunk"),
        "clients": args.clients, "rate_hz": args.rate, "seconds": args.seconds, "oversized": args.oversized,
        "just_over": args.just_over, "malformed": args.malformed, "request_mb": len(CAMERAS) * 3 * 224 * 224 / 1e6,
        "frame_limit_bytes": limit, "request_timeout_s": request_timeout_s(), "phases": phases,
        "server_exit": exit_code, "server_log_tracebacks": log.count("Traceback"),
    }
    text = report(result)
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(result, indent=1) + "\n")
        (out / "results.md").write_text(f"# fan_ros serve under hostile load\n\n`{result['command']}` ({result['date']}, "
                                        f"{result['machine']})\n\n```text\n{text}\n```\n")
        print(f"wrote {out}/results.json and results.md")
    return 0 if phases[1]["server_alive"] and exit_code == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
