"""A lifecycle node whose ``change_state`` service refuses a transition it cannot take.

rclpy 7.1.6 (the Jazzy wheel) hands any transition of a ``change_state`` request to
``rcl_lifecycle_trigger_transition_by_id``. For one that is not registered in the
current state (``activate`` while unconfigured: what ``ros2 lifecycle set /driver
activate`` sends before ``configure``; id 0; any id up to 255) rcl answers an error,
rclpy raises ``RCLError: Failed to trigger lifecycle state machine transition:
Transition is not registered`` out of the service callback, the executor re-raises it
and the node's spin ends: anyone in the ROS domain could stop the driver with one
request. rclcpp's LifecycleNode answers such a request ``success: false`` instead.

:class:`GuardedLifecycleNode` is that one workaround: it checks the request against the
transitions the state machine offers in its current state, answers ``success: false``
with one (throttled) log line naming the state and the valid transitions, and only then
lets rclpy take the transition. Drop it once the rclpy wheel checks the request itself.
"""

from __future__ import annotations

from typing import Any

from lifecycle_msgs.srv import ChangeState
from rclpy.lifecycle import LifecycleNode

#: s between two log lines about refused requests (a flood is counted, not echoed).
REFUSAL_LOG_PERIOD_S = 1.0


class GuardedLifecycleNode(LifecycleNode):
    """A :class:`rclpy.lifecycle.LifecycleNode` that survives any ``change_state`` request."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.refused_transitions = 0  #: change_state requests answered success: false
        service = getattr(self, '_service_change_state', None)
        if service is not None:  # None without the communication interface
            self._take_transition = service.callback
            service.callback = self._guarded_change_state

    def available_transitions(self) -> dict[int, str]:
        """Transition id -> label, of the transitions the current state offers."""
        return {t[0]: t[1] for t in self._state_machine.available_transitions}

    def _guarded_change_state(
        self, request: ChangeState.Request, response: ChangeState.Response
    ) -> ChangeState.Response:
        offered = self.available_transitions()
        label, transition_id = request.transition.label, request.transition.id
        known = label in offered.values() if label else transition_id in offered
        if not known:
            asked = f'label {label!r}' if label else f'id {transition_id}'
            return self._refuse(response, f'transition {asked}', offered)
        return self._take_transition(request, response)

    def _refuse(
        self, response: ChangeState.Response, asked: str, offered: dict[int, str]
    ) -> ChangeState.Response:
        self.refused_transitions += 1
        state = self._state_machine.current_state[1]
        valid = ', '.join(f'{label} ({i})' for i, label in sorted(offered.items())) or 'none'
        self.get_logger().warning(
            f'change_state refused: {asked} is not a transition of state {state!r} '
            f'(valid: {valid}; {self.refused_transitions} refused so far)',
            throttle_duration_sec=REFUSAL_LOG_PERIOD_S,
        )
        response.success = False
        return response
