"""Driver profiles: how a robot driver version names the joints of its JointState messages, and the facts a
bring-up needs (the spelling of its gripper parameter, its default speed, how it enables the arm). The data lives
in config/drivers/<name>.yaml; this module only checks and applies it.

The embodiment names each arm's joints (`arm_joint_names`: joint1..joint6, gripper for PiPER-X); a profile maps
each of those to the name the driver uses. Joint states are read through it by name; commands are published
with the driver's names, in the embodiment's order (a driver that reads commands by position gets them there).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from .errors import ConfigurationError

__all__ = ["DriverProfile", "profile_for_names", "naming_problem"]

_COMMANDS_BY = ("name", "position")


@dataclass(frozen=True)
class DriverProfile:
    name: str
    description: str
    checked_against: str  # the driver source and commit these facts were read from
    joint_names: Mapping[str, str]  # embodiment arm joint -> the driver's name for it
    commands_by: str  # how the driver reads joint commands: 'name' or 'position'
    gripper_parameter: str  # the driver's parameter that enables its gripper (its own spelling)
    gripper_scale_parameter: str  # '' where the driver has none
    default_speed_percent: float  # what it moves at when a command carries no speed
    enable: Mapping[str, Any]
    python_dependencies: tuple[str, ...]

    @classmethod
    def from_mapping(cls, data: Any, arm_joint_names: Sequence[str], source: str) -> "DriverProfile":
        """A profile from its YAML mapping; ConfigurationError naming `source` and the field otherwise."""
        if not isinstance(data, Mapping):
            raise ConfigurationError(f"{source}: a driver profile must be a mapping, got {type(data).__name__}")
        fields = ("name", "description", "checked_against", "joint_names", "commands_by", "gripper_parameter",
                  "gripper_scale_parameter", "default_speed_percent", "enable", "python_dependencies")
        missing = [f for f in fields if f not in data]
        unknown = sorted(set(data) - set(fields))
        if missing or unknown:
            raise ConfigurationError(f"{source}: fields missing {missing}, unknown {unknown}")
        names = data["joint_names"]
        if not isinstance(names, Mapping) or set(names) != set(arm_joint_names):
            raise ConfigurationError(f"{source}: joint_names must map each of {list(arm_joint_names)} to the driver's "
                                     f"name, got {names!r}")
        driver_names = [str(names[j]) for j in arm_joint_names]
        if len(set(driver_names)) != len(driver_names) or not all(driver_names):
            raise ConfigurationError(f"{source}: joint_names gives repeated or empty driver names {driver_names}")
        if data["commands_by"] not in _COMMANDS_BY:
            raise ConfigurationError(f"{source}: commands_by must be one of {list(_COMMANDS_BY)}, got {data['commands_by']!r}")
        speed = data["default_speed_percent"]
        if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not 0 < speed <= 100:
            raise ConfigurationError(f"{source}: default_speed_percent must be in (0, 100], got {speed!r}")
        if not isinstance(data["enable"], Mapping) or not isinstance(data["python_dependencies"], list):
            raise ConfigurationError(f"{source}: enable must be a mapping and python_dependencies a list")
        return cls(str(data["name"]), str(data["description"]), str(data["checked_against"]),
                   {j: str(names[j]) for j in arm_joint_names}, str(data["commands_by"]), str(data["gripper_parameter"]),
                   str(data["gripper_scale_parameter"] or ""), float(speed), dict(data["enable"]),
                   tuple(str(d) for d in data["python_dependencies"]))

    def names_for(self, arm_joint_names: Sequence[str]) -> tuple[str, ...]:
        """The driver's names of `arm_joint_names`, in that order."""
        return tuple(self.joint_names[j] for j in arm_joint_names)


def profile_for_names(names: Sequence[str], profiles: Sequence[DriverProfile]) -> DriverProfile | None:
    """The profile whose joint naming is exactly `names` (in any order), or None."""
    for profile in profiles:
        if sorted(profile.joint_names.values()) == sorted(names):
            return profile
    return None


def naming_problem(names: Sequence[str], expected: DriverProfile, known: Sequence[DriverProfile]) -> str | None:
    """Why joint states named `names` are not `expected`'s driver naming, saying which profile's they are (if any),
    or None where they are its names (any other problem with the message is not the naming)."""
    names = list(names)
    if sorted(names) == sorted(expected.joint_names.values()):
        return None
    other = profile_for_names(names, known)
    own = list(expected.joint_names.values())
    if other is not None:
        return (f"joint names {names} are driver profile '{other.name}''s, and this node reads '{expected.name}' ({own}): "
                f"set its parameter driver:={other.name}")
    return (f"joint names {names} match no driver profile (this node reads '{expected.name}': {own}; known: "
            f"{[p.name for p in known]}); add one in config/drivers/ for this driver")
