"""Parameters of the state publisher node (tuna_description.state_publisher_node) as data,
ROS-free.

The node declares them from here (tuna_common.params.declare_spec); the launcher's check
(tuna_bringup.config.validate) refuses, from the same specs and :func:`problems`, every value
the node would refuse.
"""

from typing import Any, Dict, List

from tuna_common import names
from tuna_common.spec import ParamSpec, table
from tuna_sim.params import BodyParams, FIN_JOINTS

_BODY = BodyParams()

STATE_PUBLISHER = table((
    ParamSpec('n_joints', _BODY.n_joints, 'number of actuated joints', 1, 12),
    ParamSpec('fin_joint', _BODY.fin_joint,
              'caudal fin: rigid on the last link, or on a passive joint', choices=FIN_JOINTS),
    ParamSpec('frame_prefix', '', "prefix of every frame name ('' or e.g. 'fish2/')"),
    ParamSpec('odometry', False,
              'odometry comes with every joint state (the simulator): /tf then carries both '
              'of one stamp in one message, in stamp order, whatever order they arrive in'),
    ParamSpec('publish_markers', True, 'publish the trail and caption markers'),
    ParamSpec('trail_window', 20.0, 'length of the head trail in time', 0.5, 3600.0,
              unit='s'),
    ParamSpec('trail_spacing', 0.05, 'time between trail points', 0.01, 10.0, unit='s'),
    ParamSpec('marker_period', 0.2, 'ROS time between marker updates', 0.02, 10.0,
              unit='s'),
))


def problems(values: Dict[str, Any]) -> List[str]:
    """What the node refuses beyond each parameter's own range: a bad frame prefix."""
    prefix = values.get('frame_prefix', '')
    why = names.frame_prefix_problem(prefix) if isinstance(prefix, str) else ''
    return [why] if why else []
