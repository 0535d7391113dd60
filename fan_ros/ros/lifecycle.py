"""Managed (lifecycle) nodes: the ROS 2 node state machine (unconfigured -> inactive -> active -> finalized) on
rclpy's `LifecycleNode`, with the standard services `~/change_state`, `~/get_state`, `~/get_available_states`,
`~/get_available_transitions` and `~/get_transition_graph` that `ros2 lifecycle` and nav2's lifecycle_manager
use.

A `ManagedNode` declares its parameter table (which holds `lifecycle`, fan_ros.core.parameters.LIFECYCLE) and
implements three hooks, each raising to refuse:
  configure()   load and verify what the node needs and create its endpoints; register what must be released
                on `self.resources` (a contextlib.ExitStack)
  activate()    start acting/serving; endpoints created here are destroyed again on deactivate
  deactivate()  stop acting/serving (the base then destroys what activate created)
  (cleanup)     nothing to write: `self.resources` is closed, then every publisher, subscription, client,
                service and timer created since __init__ is destroyed, so configure can run again
A refused configure (a missing, malformed or tampered file) is logged as an error naming the cause, undone the
same way, and leaves the node unconfigured; the manager's change_state call answers success=False.

`lifecycle` false (the default): `start()` (called by fan_ros.ros.run.run_node) configures and activates at
startup, and a refusal is fatal, as for a plain node. `lifecycle` true: the node starts unconfigured and waits
for a manager. Publishers made with `create_lifecycle_publisher` publish only while active.
"""

from __future__ import annotations

import traceback
from contextlib import ExitStack
from typing import Any, Callable, Mapping, Sequence

from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rclpy.lifecycle import LifecycleNode, LifecyclePublisher, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node

from ..core.errors import FanError
from ..core.parameters import Parameter
from .errors import StartupError
from .params import apply_live_changes, declare_table
from .recorder import NodeRecorder, NotRecording, node_recorder, recording_name

__all__ = ["ManagedNode", "LifecycleClient", "TransitionCallbackReturn"]

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
#: errors a hook raises to refuse a transition (the message says why); anything else is a bug, logged with its traceback
REFUSALS = (FanError, ValueError, OSError)


def _entities(node: Node) -> list[Any]:
    return [*node.publishers, *node.subscriptions, *node.clients, *node.services, *node.timers]


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions call the hooks `configure`, `activate`, `deactivate` (see the module)."""

    def __init__(self, name: str, table: Sequence[Parameter],
                 problems: Callable[[Mapping[str, Any]], Mapping[str, str]] | None = None, **node_options: Any) -> None:
        """Declare `table`; `problems(values)` -> {parameter: what is wrong} refuses values that cannot work in
        any state (a StartupError: read-only parameters do not change, so no transition could mend them).
        `node_options` go to rclpy's Node (context, namespace, ...)."""
        super().__init__(name, **node_options)
        self.table = tuple(table)
        self.managed = bool(declare_table(self, [p for p in self.table if p.name == "lifecycle"])["lifecycle"])
        self.params = declare_table(self, [p for p in self.table if p.name != "lifecycle"])
        for parameter, problem in (problems(self.params) if problems is not None else {}).items():
            raise StartupError(f"{name}: parameter '{parameter}' {problem}")
        self.resources = ExitStack()
        self.configured = False
        self.active = False
        self.attempt = 0  # configure transitions tried so far, this one included (each opens its own recording)
        self.failure: BaseException | None = None  # why the latest transition was refused
        self._base = {id(e) for e in _entities(self)}  # parameter and lifecycle services: kept for the node's life
        self._activated: list[Any] = []

    # -- the hooks ------------------------------------------------------------------------------------------------
    def configure(self) -> None:
        """Load and verify; create endpoints. Raise (a FanError naming the file) to refuse."""

    def activate(self) -> None:
        """Start acting or serving."""

    def deactivate(self) -> None:
        """Stop acting or serving."""

    # -- helpers for the hooks -----------------------------------------------------------------------------------
    def parameter_values(self) -> dict[str, Any]:
        """{name: current value} of the table (a live parameter may have changed since __init__)."""
        return {p.name: self.get_parameter(p.name).value for p in self.table}

    def open_recorder(self, record_dir: str, stem: str, metadata: Mapping[str, Any]) -> NodeRecorder | NotRecording:
        """This configuration's recording (fan_ros.ros.recorder.node_recorder; `<stem>.mcap`, then
        `<stem>_<attempt>.mcap` after a cleanup), closed when the node is cleaned up or shut down."""
        recorder = node_recorder(self, record_dir, recording_name(stem, self.attempt), metadata)
        self.resources.callback(recorder.close)
        return recorder

    def apply_live_changes(self, setters: Mapping[str, Callable[[Any], None]]) -> None:
        """fan_ros.ros.params.apply_live_changes for the table, each setter called only while the node is
        configured (an unconfigured node reads the new value when it is configured)."""
        apply_live_changes(self, self.table, {name: (lambda value, f=f: f(value) if self.configured else None)
                                              for name, f in setters.items()})

    @property
    def state_label(self) -> str:
        """'unconfigured', 'inactive', 'active', 'finalized' (or a transition state's label)."""
        return self._state_machine.current_state[1]

    # -- start and stop ---------------------------------------------------------------------------------------
    def start(self) -> None:
        """Configure and activate now (lifecycle false; a refusal raises, ending the process as a startup
        error), or wait, unconfigured, for a lifecycle manager (lifecycle true)."""
        if self.managed:
            self.get_logger().info(f"lifecycle: {self.state_label}; waiting for a lifecycle manager "
                                   f"({self.get_fully_qualified_name()}/change_state: configure, then activate)")
            return
        for trigger in (self.trigger_configure, self.trigger_activate):
            if trigger() != SUCCESS:
                failure = self.failure or StartupError(f"{self.get_name()}: could not start (state {self.state_label})")
                raise failure

    def close(self) -> None:
        """The process ends (run_node): the shutdown transition from wherever the node is, releasing everything."""
        if self.state_label in ("unconfigured", "inactive", "active"):
            self.trigger_shutdown()

    # -- rclpy's transition callbacks -------------------------------------------------------------------------
    def _refused(self, transition: str, exc: BaseException) -> TransitionCallbackReturn:
        self.failure = exc
        if self.managed:  # (at startup the process reports it: run_node's [FATAL] line or a traceback)
            detail = str(exc) if isinstance(exc, REFUSALS) else traceback.format_exc()
            self.get_logger().error(f"{transition} failed: {detail}; the node stays {self._state_after(transition)}")
        return FAILURE

    @staticmethod
    def _state_after(transition: str) -> str:
        return {"configure": "unconfigured", "activate": "inactive"}.get(transition, "as it was")

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.failure = None
        self.attempt += 1
        try:
            self.configure()
        except Exception as exc:  # noqa: BLE001 - any refusal or bug leaves the node unconfigured, said why
            self._release()
            return self._refused("configure", exc)
        self.configured = True
        self._said("configured: inactive")
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.failure = None
        before = {id(e) for e in _entities(self)}
        try:
            self.activate()
        except Exception as exc:  # noqa: BLE001 - as for configure: the node stays inactive
            self._activated = [e for e in _entities(self) if id(e) not in before]
            self._destroy(self._activated)
            return self._refused("activate", exc)
        self._activated = [e for e in _entities(self) if id(e) not in before]
        self.active = True
        self._said("activated: active")
        return super().on_activate(state)  # (enables the lifecycle publishers)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop()
        self._said("deactivated: inactive")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self._said("cleaned up: unconfigured")
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop()
        self._release()
        self._said("shut down: finalized")
        return super().on_shutdown(state)

    def _said(self, what: str) -> None:
        if self.managed:  # (a node that started itself says what it does in its own words)
            self.get_logger().info(f"lifecycle: {what}")

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop()
        self._release()
        return SUCCESS  # back to unconfigured

    def _stop(self) -> None:
        if self.active:
            self.active = False
            try:
                self.deactivate()
            finally:
                self._destroy(self._activated)
                self._activated = []

    def _release(self) -> None:
        """Undo configure: close what it opened, then destroy every endpoint made since __init__."""
        self.configured = False
        try:
            self.resources.close()
        finally:
            self.resources = ExitStack()
            self._destroy([e for e in _entities(self) if id(e) not in self._base])

    def _destroy(self, entities: Sequence[Any]) -> None:
        for entity in entities:
            if isinstance(entity, LifecyclePublisher):
                self.destroy_lifecycle_publisher(entity)
            else:
                for kind in ("publisher", "subscription", "client", "service", "timer"):
                    if getattr(self, f"destroy_{kind}")(entity):
                        break


class LifecycleClient:
    """What `ros2 lifecycle` does, from an rclpy node: the managed node `target`'s (its name, or namespace/name)
    services. Each call returns a future; `spin` (e.g. an executor's spin_until_future_complete) drives it."""

    def __init__(self, node: Node, target: str) -> None:
        self.target = target.rstrip("/")
        self.change_state = node.create_client(ChangeState, f"{self.target}/change_state")
        self.get_state = node.create_client(GetState, f"{self.target}/get_state")
        self.get_available_transitions = node.create_client(GetAvailableTransitions,
                                                            f"{self.target}/get_available_transitions")

    def ready(self) -> bool:
        return all(c.service_is_ready() for c in (self.change_state, self.get_state, self.get_available_transitions))

    def change(self, transition: str):
        """Future of a ChangeState.Response (`success`) for `transition` by its label, as `ros2 lifecycle set`
        takes it: configure, activate, deactivate, cleanup, shutdown (rcl finds the one that starts from the
        current state, so shutdown works from unconfigured, inactive and active alike; an unknown label fails)."""
        request = ChangeState.Request()
        request.transition.label = transition
        return self.change_state.call_async(request)

    def state(self):
        """Future of a GetState.Response (`current_state.label`)."""
        return self.get_state.call_async(GetState.Request())

    def transitions(self):
        """Future of a GetAvailableTransitions.Response (`available_transitions[i].transition.label`)."""
        return self.get_available_transitions.call_async(GetAvailableTransitions.Request())

