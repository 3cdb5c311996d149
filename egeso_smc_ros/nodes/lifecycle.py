"""Lifecycle requests that the node's state does not allow: refused, never fatal.

rclpy 7.1.6's ``LifecycleNode`` raises out of its ``change_state`` service callback when the
requested transition is not one of the current state's (``Failed to trigger lifecycle state
machine transition: Transition is not registered``), and under the EventsExecutor a callback's
exception ends the process. A lifecycle manager's or an operator's wrong request (``activate``
while unconfigured, sent by id as managers and ``ros2 service call`` do) would take the node
down, and with the hardware bridge the arm's only safety layer. ``ros2 lifecycle set`` checks
the available transitions itself; a request by id does not.
"""

from __future__ import annotations

from typing import Any

from rclpy.lifecycle import LifecycleNode


def available_transitions(node: LifecycleNode) -> dict[int, str]:
    """The transitions of the node's current state: id -> label."""
    # The state machine's own list, as the get_available_transitions service answers it.
    return {entry[0]: entry[1] for entry in node._state_machine.available_transitions}


def current_state_label(node: LifecycleNode) -> str:
    return str(node._state_machine.current_state[1])


def refuse_unavailable_transitions(node: LifecycleNode) -> None:
    """Make the node's ``change_state`` service answer ``success: false`` (and log one line
    naming the request and the state) for a transition its current state does not have, and
    leave the node as it was, instead of raising."""
    service = node._service_change_state
    accepted = service.callback

    def on_change_state(request: Any, response: Any) -> Any:
        available = available_transitions(node)
        label, transition_id = request.transition.label, request.transition.id
        known = label in available.values() if label else transition_id in available
        if not known:
            asked = f"'{label}'" if label else f"id {transition_id}"
            offered = ", ".join(f"{name} [{i}]" for i, name in sorted(available.items()))
            node.get_logger().warning(
                f"lifecycle: transition {asked} refused in state '{current_state_label(node)}' "
                f"(available: {offered})"
            )
            response.success = False
            return response
        return accepted(request, response)

    service.callback = on_change_state
