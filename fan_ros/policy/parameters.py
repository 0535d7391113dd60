"""The `policy` node's parameters (fan_ros.core.parameters rows) and the checks across them, without ROS."""

from __future__ import annotations

from typing import Any, Mapping

from ..config import DEFAULT_EMBODIMENT, driver_parameter
from ..core.parameters import LIFECYCLE, Parameter
from ..core.wire import NORMALIZATION_MODES

__all__ = ["POLICY_PARAMETERS", "parameter_problems"]

POLICY_PARAMETERS = (
    Parameter("checkpoint", "", "Policy checkpoint folder (model.safetensors + metadata.json); backend torch"),
    Parameter("backend", "torch", "Policy backend: torch (a checkpoint in this process) | openpi (a policy server "
              "speaking openpi's websocket protocol: openpi's serve_policy or fan_ros serve)"),
    Parameter("server_url", "", "openpi: the policy server, ws://HOST:PORT"),
    Parameter("server_api_key", "", "openpi: the key `fan_ros serve --api-key` asks of clients on other machines "
              "(never recorded)"),
    Parameter("normalization", "", "openpi, required: node (this node normalizes, the server is identity) | server "
              "(physical values on the wire, the server normalizes with the frozen statistics)"),
    Parameter("layout", "fan", "openpi: wire conventions, config/openpi/<name>_layout.yaml or a path: fan (FAN's "
              "own) | aloha (openpi's ALOHA servers: gripper 0=closed..1=open, absolute joint targets) | aloha_delta "
              "(ALOHA gripper, FAN's delta joints; fan_ros serve); its action_space must equal the server's "
              "fan_action_space"),
    Parameter("prompt", "", "openpi: the prompt sent with every observation (fan_ros serve: the task name)"),
    Parameter("reconnect_min_s", 0.25, "openpi: first reconnect delay [s]; doubles per failed attempt", at_least=0.0),
    Parameter("reconnect_max_s", 5.0, "openpi: largest reconnect delay [s]", at_least=0.0),
    Parameter("request_timeout_s", 2.0, "openpi: a reply later than this drops the connection (hold, reconnect) [s]",
              at_least=0.0),
    Parameter("stats_source", "server", "Where the statistics come from: server | file"),
    Parameter("stats_file", "", "Statistics file when stats_source is 'file'"),
    Parameter("control_rate_hz", 30.0, "Control rate [Hz]: ticks follow the robot's joint states, one per period of "
              "their stamps (sim time under use_sim_time)", at_least=1e-3, at_most=1000.0, live=True),
    Parameter("stale_after_s", 0.2, "Joint states that stopped arriving this long ago [s, wall clock] make the node "
              "hold", at_least=1e-3, live=True),
    Parameter("replan_every", 1, "Run the policy every N ticks, executing its action chunk in between", at_least=1,
              live=True),
    Parameter("speed_percent", 0.0, "Joint commands' speed for the PiPER driver, 1-100 % (sent as the command's last "
              "velocity); 0 = not sent: the driver's default (its profile's default_speed_percent: 100 for piper_ros_main, "
              "30 for piper_ros_no_aloha)", at_least=0.0, at_most=100.0),
    Parameter("gripper_effort", 0.0, "Gripper force for the PiPER driver, 0.5-3 N (sent as the command's last effort); "
              "0 = not sent", at_least=0.0, at_most=3.0),
    Parameter("embodiment", DEFAULT_EMBODIMENT, "Embodiment name or YAML path"),
    driver_parameter(),
    Parameter("single_arm", "auto", "auto (from the checkpoint, or the policy server's metadata 'single_arm') | "
              "true | false: keep the left arm still"),
    Parameter("record_dir", "", "Folder for this node's MCAP recording ('' = do not record)"),
    Parameter("cameras", [""], "Camera namespaces whose color/image_raw must be fresh to act (e.g. "
              "['cam_head', 'cam_left_wrist']); [''] = none. A stale camera holds like a stale joint topic"),
    Parameter("task", "", "The task to perform, from the checkpoint's task vocabulary ('' = its first task)"),
    Parameter("perception_objects", [""], "A checkpoint or policy server with context: the perceived objects in its "
              "slot order ([''] = the ones the checkpoint's observation spec names; a server's metadata fan_context "
              "names them, and backend openpi needs them set)"),
    Parameter("horizon_s", 0.0, "A checkpoint or policy server with context: the task's horizon [s], the phase's "
              "denominator (0 = the checkpoint's observation spec's; backend openpi needs it set)", at_least=0.0),
    LIFECYCLE,
)


def parameter_problems(a: Mapping[str, Any]) -> dict[str, str]:
    """{parameter: what is wrong with it} for values that do not go together (ranges are declared, not here)."""
    backend, normalization = a["backend"], a["normalization"]
    problems = {
        "backend": backend not in ("torch", "openpi") and f"must be 'torch' or 'openpi', not {backend!r}",
        "checkpoint": backend == "torch" and not a["checkpoint"] and "is required with backend 'torch'",
        "server_url": backend == "openpi" and not a["server_url"] and "(ws://HOST:PORT) is required with backend 'openpi'",
        "normalization": backend == "openpi" and normalization not in NORMALIZATION_MODES
        and f"must be chosen explicitly with backend 'openpi': one of {NORMALIZATION_MODES}, not {normalization!r}",
        "stats_source": a["stats_source"] not in ("server", "file")
        and f"must be 'server' or 'file', not {a['stats_source']!r}",
        "single_arm": a["single_arm"] not in ("auto", "true", "false", True, False)
        and f"must be auto, true or false, not {a['single_arm']!r}",
    }
    return {name: problem for name, problem in problems.items() if problem}
