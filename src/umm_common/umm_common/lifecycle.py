"""Managed (lifecycle) nodes, as ros2_control and nav2 drive their hardware (docs/design.md,
"Managed nodes"): the states and transitions of ``rclpy.lifecycle``, one shape for every umm
node that faces the drives or estimates for them (sim, controller, observer, idp).

    unconfigured --configure--> inactive --activate--> active
                 <--cleanup---           <--deactivate--

- **configure**: declare and validate the node's parameters, load its files, build the core,
  create its publishers, subscriptions and timers (:meth:`ManagedNode.configure`). A
  ConfigError fails the transition with the error logged (file, field, what is wrong); whatever
  was created is destroyed again, so nothing runs half-configured.
- **activate**: the node starts working (:meth:`ManagedNode.activate`): publishing states,
  answering them.
- **deactivate**: it stops (:meth:`ManagedNode.deactivate`); a hardware-facing node holds its
  safe output (the controller answers every state with 0 V / zero current, the simulator's
  amplifiers apply zero).
- **cleanup** (and **shutdown**, and the error path): everything configure created is
  destroyed; the node is as after construction.

``realtime_priority`` (default 0): the process that runs the node puts all its threads on
SCHED_FIFO at that priority once its nodes are built (umm_common.timing.realtime_scheduling;
the highest of its nodes' values), as ros2_control's controller_manager does with its
``thread_priority``; where the system refuses (no CAP_SYS_NICE, no rtprio limit) it says so and
runs on normal scheduling.

``autostart`` (default true, nav2's lifecycle_manager word): the node configures and activates
itself at construction, so ``ros2 run umm_sim sim_node`` alone runs as before, and a
ConfigError at configure is raised from the constructor (``run_node``: one line, exit 2, nothing
started). The launcher starts every managed node with ``autostart: false`` and drives the
transitions through the standard lifecycle services (``<node>/change_state``,
``<node>/get_state``), waiting on each node's state.
"""
from __future__ import annotations

import traceback

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rcl_interfaces.msg import ParameterDescriptor

from .config import ConfigError
from .timing import freeze_startup_heap, warm_caller_lookup

#: parameters of every managed node (not in the nodes' own tables: they belong to the lifecycle
#: and to the process the node runs in)
AUTOSTART = "autostart"
REALTIME_PRIORITY = "realtime_priority"


class ManagedNode(LifecycleNode):
    """An rclpy lifecycle node whose :meth:`configure` builds everything (subclasses override
    configure / activate / deactivate / cleanup_core; the transition plumbing is here)."""

    def __init__(self, node_name: str, **kwargs):
        self._entities = []          # what configure created (publishers, subscriptions, timers)
        self._configuring = False
        self._param_callbacks = []
        self.configured_hooks = []   # called after each successful configure (a composed process re-wires)
        self.active = False
        self.configured = False
        self.config_error = None     # the ConfigError (or exception) of the last failed configure
        self.exit_code = None
        super().__init__(node_name, **kwargs)
        if not self.has_parameter(AUTOSTART):
            self.declare_parameter(AUTOSTART, True, ParameterDescriptor(
                name=AUTOSTART, description="configure and activate at start (false: wait for the lifecycle "
                                            "services, as the launcher drives them)", read_only=True))
        if not self.has_parameter(REALTIME_PRIORITY):
            # dynamically typed: a value of another type (50.5, "high") reaches the node's validation,
            # which names the file and the field, instead of failing the declaration with a traceback
            self.declare_parameter(REALTIME_PRIORITY, 0, ParameterDescriptor(
                name=REALTIME_PRIORITY, description="0: normal scheduling; 1-99: every thread of the node's process "
                                                    "on SCHED_FIFO at that priority (as controller_manager's "
                                                    "thread_priority; needs CAP_SYS_NICE or an rtprio limit)",
                read_only=True, dynamic_typing=True))
        if self.get_parameter(AUTOSTART).value is True:
            self.trigger_configure()
            if self.config_error is not None:
                raise self.config_error
            self.trigger_activate()

    # -- what a node provides -------------------------------------------------------------
    def configure(self) -> None:
        """Validate the parameters, load the files, build the core, create the entities."""

    def activate(self) -> None:
        """Start working (called after ``active`` is set)."""

    def deactivate(self) -> None:
        """Stop working; hold the safe output (called after ``active`` is cleared)."""

    def cleanup_core(self) -> None:
        """Drop what configure built beyond the entities (they are destroyed here)."""

    # -- rclpy's create_* during configure are remembered, to be destroyed by cleanup -----
    def create_publisher(self, *args, **kwargs):
        return self._own(super().create_publisher(*args, **kwargs))

    def create_subscription(self, *args, **kwargs):
        return self._own(super().create_subscription(*args, **kwargs))

    def create_timer(self, *args, **kwargs):
        return self._own(super().create_timer(*args, **kwargs))

    def _own(self, entity):
        if self._configuring:
            self._entities.append(entity)
        return entity

    def keep_parameter_callbacks(self, *callbacks) -> None:
        """(kind, callback) pairs, kind "on_set" or "post_set": parameter callbacks added by
        configure (umm_common.runtime.declare_parameters), removed again by cleanup."""
        self._param_callbacks.extend(callbacks)

    # -- transitions ----------------------------------------------------------------------
    def on_configure(self, state) -> TransitionCallbackReturn:
        self._entities = []
        self.config_error = None
        self._configuring = True
        try:
            self.configure()
        except Exception as exc:     # ConfigError: bad input; anything else a bug, with its traceback
            self.config_error = exc
            text = str(exc) if isinstance(exc, ConfigError) else \
                f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
            self.get_logger().error(f"configure failed: {text}")
            self._destroy_entities()
            return TransitionCallbackReturn.FAILURE
        finally:
            self._configuring = False
        self.configured = True
        for hook in list(self.configured_hooks):
            hook()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        params = getattr(self, "params", None) or {}
        if params.get("timing") == "realtime" or params.get("mode") == "realtime":
            warm_caller_lookup()     # its first log line in the loop: not 150 ms
            freeze_startup_heap()    # a loop with deadlines: no collector pass over the start-up heap
        self.active = True
        self.activate()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.active = False
        self.deactivate()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        if self.active:
            self.active = False
            self.deactivate()
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state) -> TransitionCallbackReturn:
        self.active = False
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        if self.configured:
            self.cleanup_core()
        self._destroy_entities()
        self.configured = False

    def _destroy_entities(self) -> None:
        """What configure created, and its parameter callbacks."""
        entities, self._entities = self._entities, []
        for entity in reversed(entities):
            kind = type(entity).__name__
            try:
                if kind == "Timer":
                    self.destroy_timer(entity)
                elif kind == "Subscription":
                    self.destroy_subscription(entity)
                else:
                    self.destroy_publisher(entity)
            except Exception:  # already destroyed with the node
                pass
        for kind, callback in self._param_callbacks:
            remove = (self.remove_on_set_parameters_callback if kind == "on_set"
                      else self.remove_post_set_parameters_callback)
            try:
                remove(callback)
            except ValueError:   # already removed
                pass
        self._param_callbacks = []
