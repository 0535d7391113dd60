"""Where the package's config files are, and loading the embodiment YAML (kept out of the numpy-only core)."""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path
from typing import Any

import yaml

from .core.embodiment import Embodiment
from .core.errors import ConfigurationError, EmbodimentError

__all__ = ["config_dir", "dds_profile", "load_embodiment", "load_layout", "DEFAULT_EMBODIMENT", "read_yaml"]

DEFAULT_EMBODIMENT = "piper_x_bimanual"


def config_dir() -> Path:
    """The config/ folder: $FAN_ROS_CONFIG_DIR, the source tree, or the installed share/fan_ros/config."""
    override = os.environ.get("FAN_ROS_CONFIG_DIR")
    candidates = [Path(override)] if override else []
    candidates += [
        Path(__file__).resolve().parent.parent / "config",  # source checkout / editable install
        Path(sys.prefix) / "share" / "fan_ros" / "config",  # pip or colcon install
    ]
    for candidate in candidates:
        if (candidate / "embodiment").is_dir():
            return candidate
    raise FileNotFoundError(f"fan_ros config directory not found; looked in {[str(c) for c in candidates]}")


def dds_profile() -> Path | None:
    """config/fastdds_profile.xml (16 MiB shared memory for camera frames), or None where it is not installed."""
    try:
        profile = config_dir() / "fastdds_profile.xml"
    except FileNotFoundError:
        return None
    return profile if profile.is_file() else None


#: The largest YAML file read (embodiments, checklists, layouts, routines: a few kilobytes each).
MAX_YAML_BYTES = 1 << 20


class _NoAliasLoader(yaml.SafeLoader):
    """safe_load without anchors and aliases: a 1.5 kB file of nested aliases (a billion laughs) expanded to
    more than 2 GiB; no fan_ros file needs them."""

    def compose_node(self, parent, index):  # noqa: ANN001 - PyYAML's signature
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise yaml.composer.ComposerError(None, None, "aliases (*name) are not accepted", mark)
        return super().compose_node(parent, index)


def read_yaml(path: str | os.PathLike[str]) -> Any:
    """The parsed contents of a YAML file: a regular file of at most MAX_YAML_BYTES, without aliases."""
    path = Path(path)
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            raise EmbodimentError(f"{path}: not a regular file (a directory, device or FIFO); refusing to read it")
        if info.st_size > MAX_YAML_BYTES:
            raise EmbodimentError(f"{path}: {info.st_size} bytes, more than the {MAX_YAML_BYTES} accepted for a YAML file")
        with open(path, encoding="utf-8") as f:
            return yaml.load(f, Loader=_NoAliasLoader)  # noqa: S506 - a SafeLoader
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None
    except UnicodeDecodeError as exc:
        raise EmbodimentError(f"{path}: not UTF-8 text ({exc})") from exc
    except yaml.YAMLError as exc:
        raise EmbodimentError(f"{path}: not valid YAML ({exc})") from exc


def load_embodiment(name_or_path: str | os.PathLike[str] = DEFAULT_EMBODIMENT) -> Embodiment:
    """An embodiment by name (config/embodiment/<name>.yaml) or by path."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = config_dir() / "embodiment" / f"{name_or_path}.yaml"
    return Embodiment.from_mapping(read_yaml(path), str(path))


def load_layout(name_or_path: str | os.PathLike[str], embodiment: Embodiment | None = None):
    """A peer layout (fan_ros.core.layout.PeerLayout) by name (config/openpi/<name>_layout.yaml) or by path."""
    from .core.layout import PeerLayout

    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = config_dir() / "openpi" / f"{name_or_path}_layout.yaml"
        if not path.is_file():
            known = sorted(p.name[: -len("_layout.yaml")] for p in (config_dir() / "openpi").glob("*_layout.yaml"))
            raise FileNotFoundError(f"{path}: no such layout (known layouts: {known}, or give a .yaml path)")
    embodiment = embodiment or load_embodiment()
    return PeerLayout.from_mapping(read_yaml(path), embodiment.names, embodiment.gripper_mask, str(path))


#: The driver profile nodes assume unless told (config/drivers/<name>.yaml): the one the sim bridge mirrors.
DEFAULT_DRIVER = "piper_ros_main"


def load_driver(name_or_path: str | os.PathLike[str] = DEFAULT_DRIVER, embodiment: Embodiment | None = None):
    """A driver profile (fan_ros.core.drivers.DriverProfile) by name (config/drivers/<name>.yaml) or by path."""
    from .core.drivers import DriverProfile

    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = config_dir() / "drivers" / f"{name_or_path}.yaml"
        if not path.is_file():
            raise ConfigurationError(f"driver {str(name_or_path)!r}: no such profile {path} (known: {driver_names()}, "
                                     "or give a .yaml path)")
    embodiment = embodiment or load_embodiment()
    return DriverProfile.from_mapping(read_yaml(path), embodiment.arm_joint_names, str(path))


def driver_names() -> list[str]:
    """The driver profiles config/drivers/ holds."""
    return sorted(p.stem for p in (config_dir() / "drivers").glob("*.yaml"))


def driver_profiles(name_or_path: str, embodiment: Embodiment):
    """The driver profile a node reads and writes joints through, and every profile config/drivers/ holds (so
    joint states named as another driver's are named as such)."""
    return load_driver(name_or_path, embodiment), [load_driver(n, embodiment) for n in driver_names()]


def driver_parameter():
    """The `driver` parameter of every node that talks to the arms' drivers (fan_ros.core.parameters row)."""
    from .core.parameters import Parameter

    return Parameter("driver", DEFAULT_DRIVER, f"Driver profile, config/drivers/<name>.yaml or a path: how the arm "
                     f"driver names its joints ({', '.join(driver_names())}; the sim bridge is piper_ros_main)")
