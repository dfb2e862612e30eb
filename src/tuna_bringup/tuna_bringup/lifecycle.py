"""Lifecycle transitions of a managed node through its services (lifecycle_msgs), as the
ros2 CLI's ``lifecycle`` verbs make them: for the launcher, which drives the H-bridge bridge,
and for ``tuna lifecycle``, ``tuna arm`` and ``tuna disarm``.

Arming is configure (when unconfigured) then activate; disarming is deactivate. The node's
own reason for a refused transition is on /diagnostics (its status message).
"""

import sys
import time
from typing import Callable, Optional, Tuple

# The transitions a user asks for by label (lifecycle_msgs/Transition), as ros2 lifecycle set.
TRANSITIONS = ('configure', 'activate', 'deactivate', 'cleanup', 'shutdown')
BRIDGE = 'hbridge'
TRANSITION_WAIT_S = 20.0   # a configure waits for the board's handshake (configure_timeout)
# (from state, goal) -> the transitions that take a node there, as the lifecycle's state machine.
PATHS = {('unconfigured', 'active'): ('configure', 'activate'),
         ('inactive', 'active'): ('activate',),
         ('active', 'inactive'): ('deactivate',)}
GOAL_MEANS = {'active': 'armed', 'inactive': 'disarmed, coils off'}
WHY_REFUSED = {'configure': ' (the port or the board: see its /diagnostics)'}


def wait_future(fut, timeout: float, spin: Optional[Callable[[float], None]]) -> bool:
    """Until ``fut`` is done or ``timeout`` (s) has passed; ``spin(dt)`` spins the caller's
    node (None: an executor spins it already). Returns whether it is done."""
    end = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < end:
        if spin is None:
            time.sleep(0.01)
        else:
            spin(0.05)
    return fut.done()


class Lifecycle:
    """The lifecycle services of one node (name relative to the caller's namespace)."""

    def __init__(self, node, target: str, spin: Optional[Callable[[float], None]]) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState
        self.node, self.target, self.spin = node, target, spin
        self._get = node.create_client(GetState, f'{target}/get_state')
        self._change = node.create_client(ChangeState, f'{target}/change_state')

    def ready(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._get.service_is_ready() and self._change.service_is_ready():
                return True
            if self.spin is None:
                time.sleep(0.05)
            else:
                self.spin(0.05)
        return False

    def state(self, timeout: float) -> Optional[Tuple[str, int]]:
        """(label, id) of the node's current state, or None without an answer."""
        from lifecycle_msgs.srv import GetState
        fut = self._get.call_async(GetState.Request())
        if not wait_future(fut, timeout, self.spin):
            return None
        s = fut.result().current_state
        return s.label, s.id

    def change(self, label: str, timeout: float) -> Optional[bool]:
        """Take transition ``label``: True done, False refused, None no answer."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        fut = self._change.call_async(ChangeState.Request(transition=Transition(label=label)))
        if not wait_future(fut, timeout, self.spin):
            return None
        return bool(fut.result().success)

    def goto(self, goal: str, timeout: float) -> Tuple[bool, str]:
        """Take the transitions from the current state to ``goal`` ('active' or 'inactive',
        by :data:`PATHS`): (done, what happened)."""
        st = self.state(timeout)
        if st is None:
            return False, f'{self.target} does not answer get_state'
        if st[0] == goal:
            return True, f'already {goal} ({GOAL_MEANS[goal]})'
        path = PATHS.get((st[0], goal))
        if path is None:
            if goal == 'inactive':   # nothing armed to disarm
                return True, f'not armed (state {st[0]})'
            return False, f'cannot reach {goal} from state {st[0]}'
        for label in path:
            ok = self.change(label, timeout)
            if not ok:
                return False, (f'{label} ' + ('refused' if ok is False else 'not answered')
                               + WHY_REFUSED.get(label, ''))
        return True, f'{goal} ({GOAL_MEANS[goal]})'

    def arm(self, timeout: float) -> Tuple[bool, str]:
        """configure if unconfigured, then activate: (done, what happened)."""
        return self.goto('active', timeout)

    def disarm(self, timeout: float) -> Tuple[bool, str]:
        """deactivate if active; any other state is already disarmed."""
        return self.goto('inactive', timeout)

    def close(self) -> None:
        self.node.destroy_client(self._get)
        self.node.destroy_client(self._change)


# ---------------------------------------------------------------------- the commands
def _resolve(s, name: str) -> str:
    from .introspect import resolve
    return resolve(name, s.namespace)


def _managed(s, name: str) -> 'Lifecycle':
    from .introspect import NotThere
    lc = Lifecycle(s.node, _resolve(s, name), s.spin)
    if not lc.ready(s.timeout):
        lc.close()
        raise NotThere(f'node {_resolve(s, name)} offers no lifecycle services within '
                       f'{s.timeout:g} s (ROS domain {s.domain})')
    return lc


def cmd_lifecycle_get(s, a) -> int:
    """As ros2 lifecycle get: 'label [id]'."""
    lc = _managed(s, a.node)
    st = lc.state(s.timeout)
    if st is None:
        print(f'error: {lc.target} does not answer get_state', file=sys.stderr)
        return 1
    print(f'{st[0]} [{st[1]}]')
    return 0


def cmd_lifecycle_set(s, a) -> int:
    """As ros2 lifecycle set: 'Transitioning successful' or 'Transitioning failed'."""
    lc = _managed(s, a.node)
    ok = lc.change(a.transition, max(s.timeout, TRANSITION_WAIT_S))
    if ok:
        print('Transitioning successful')
        return 0
    print('Transitioning failed' + ('' if ok is False else ': no answer'), file=sys.stderr)
    return 1


def _arm_or_disarm(s, a, arm: bool) -> int:
    lc = _managed(s, BRIDGE)
    done, what = (lc.arm if arm else lc.disarm)(max(s.timeout, TRANSITION_WAIT_S))
    print(f'{lc.target}: {what}', file=sys.stdout if done else sys.stderr)
    return 0 if done else 1


def add_parsers(sub) -> None:
    """`tuna lifecycle get|set`, `tuna arm`, `tuna disarm`."""
    from .introspect import _common
    lp = sub.add_parser('lifecycle', help='lifecycle state of a managed node: get, set')
    ls = lp.add_subparsers(dest='verb', required=True)
    p = ls.add_parser('get', help='the current state (as ros2 lifecycle get)')
    p.add_argument('node', help='node name (relative: in the namespace), e.g. hbridge')
    _common(p)
    p.set_defaults(introspect=cmd_lifecycle_get)
    p = ls.add_parser('set', help='take a transition (as ros2 lifecycle set)')
    p.add_argument('node')
    p.add_argument('transition', choices=TRANSITIONS)
    _common(p)
    p.set_defaults(introspect=cmd_lifecycle_set)
    for verb, arm, what in (
            ('arm', True, 'arm the H-bridge bridge: configure it if needed, then activate'),
            ('disarm', False, 'disarm the H-bridge bridge: deactivate (coils off, port kept)')):
        p = sub.add_parser(verb, help=what)
        _common(p)
        p.set_defaults(introspect=lambda s, a, arm=arm: _arm_or_disarm(s, a, arm))
