"""`fan_ros serve`: serve a fan_ros checkpoint over openpi's websocket protocol."""

from __future__ import annotations

import argparse

from ..core.wire import NORMALIZATION_MODES
from .commands import add_command
from .errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "serve", cmd_serve)
    p.add_argument("checkpoint", metavar="CHECKPOINT", help="checkpoint folder (model.safetensors + metadata.json)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000; 0 = any free port, printed)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1, this machine only; "
                   "0.0.0.0 opens it to the network, with a warning: use --api-key there)")
    p.add_argument("--api-key", metavar="KEY", help="a shared key clients on other machines must send (openpi-client's "
                   "api_key, header 'Authorization: Api-Key KEY'); loopback clients need none")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="answer a request that takes longer than this with an error (default 10 s)")
    p.add_argument("--normalization", choices=NORMALIZATION_MODES, default="node", help="who normalizes (default node)")
    p.add_argument("--stats", metavar="STATS.json", help="the frozen statistics (fingerprint must equal the checkpoint's)")
    p.add_argument("--layout", default="fan", help="wire layout name or YAML path (default fan)")


def cmd_serve(args: argparse.Namespace) -> int:
    """serve a checkpoint over openpi's websocket protocol (for `policy` with backend:=openpi)

    Serve a fan_ros policy checkpoint over openpi's websocket protocol (msgpack with numpy arrays, metadata with the
    statistics' fingerprint on connect, GET /healthz, errors as a text frame), so a robot PC runs `policy` with
    backend:=openpi against a model on another machine; openpi-client talks to it too.

    after the options:
    normalization (choose the same on the robot; the robot refuses a server that says otherwise):
      node    the robot normalizes the state and denormalizes the actions; this server applies no statistics
      server  the wire carries physical values; this server normalizes with --stats (the checkpoint's statistics)
    layout: the wire's conventions (config/openpi/<name>_layout.yaml or a path): 'fan' (default, FAN's own) or
    'aloha_delta' (ALOHA's 0 = closed .. 1 = open gripper, FAN's delta joints). A non-identity layout needs --stats in
    node mode too. 'aloha' (absolute joint targets, openpi's own ALOHA servers) is refused: a fan_ros model predicts
    deltas. The metadata says fan_action_space 'delta'; the robot refuses a server whose action space differs.
    context: a checkpoint whose observation has context features (a perception policy, what `fan_ros train`
    makes by default: tool-centre-point and object poses, the episode phase) needs them in every request under
    'context', the (context_dim,) row fan_ros.policy.context.context_row builds, as is in both normalization
    modes; the metadata's 'fan_context' gives its width, layout, objects and horizon (None: the policy needs
    none), and a request without it is answered with an error naming the key.

    examples:
      fan_ros serve build/policies/press_button --port 8000
      fan_ros serve build/policies/press_button --normalization server --stats config/stats/sample_calibration.json \\
          --layout aloha_delta --host 0.0.0.0 --api-key "$(cat ~/.fan_ros_key)"
      curl http://localhost:8000/healthz
    """
    from ..config import load_layout
    from ..core.stats_file import NormStats
    from ..policy.serving import ServedPolicy, is_loopback, serve

    import sys


    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be 0..65535, got {args.port}")
    if not args.timeout > 0:
        raise UsageError(f"--timeout must be > 0 s, got {args.timeout}")
    if not is_loopback(args.host):
        print(f"fan_ros serve: warning: listening on {args.host}, reachable from other machines"
              + ("" if args.api_key else " by anyone (no --api-key)"), file=sys.stderr, flush=True)
    stats = NormStats.load(args.stats) if args.stats else None
    policy = ServedPolicy(args.checkpoint, args.normalization, load_layout(args.layout), stats)
    meta = policy.metadata

    def ready(port: int) -> None:
        print(f"fan_ros serve: {args.checkpoint} on ws://{args.host}:{port} (statistics {meta['fan_stats_fingerprint']}, "
              f"normalization {args.normalization}, layout {meta['fan_layout']}, horizon {meta['action_horizon']}); "
              f"GET /healthz", flush=True)
        if context := meta["fan_context"]:
            objects = ", ".join(context["objects"]) or "named by the deployment"
            print(f"fan_ros serve: the policy sees {context['dim']} context features: every request carries "
                  f"'{context['key']}' ({context['dim']},), the row fan_ros.policy.context.context_row builds from "
                  f"the tcp poses, the objects ({objects}) and the phase over {context['horizon_s']:g} s; "
                  f"metadata 'fan_context' describes it", flush=True)

    try:
        serve(policy, args.host, args.port, ready, api_key=args.api_key, timeout_s=args.timeout)
    except OSError as exc:  # the port in use, an address this machine does not have
        raise UsageError(f"cannot listen on {args.host}:{args.port}: {exc.strerror or exc}") from exc
    print("fan_ros serve: stopped", flush=True)
    return 0
