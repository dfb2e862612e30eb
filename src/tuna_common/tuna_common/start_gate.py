"""The start check of the node that stands for the fish in a lockstep run (the simulator, or the
bridge to a lockstep board): its first step is published only once DDS has matched every
endpoint of it with the graph.

The graph (discovery) can list a subscriber before the writer has matched it, and a peer's
view can lag this node's: so each output must have matched at least the subscribers the
launcher's graph has (parameters ``start_subscribers_<key>``, set by the launcher) and as many
as this node's graph view lists, and each input (a joint's coil command or reference) at least
``start_publishers_inputs`` publishers and as many as the graph lists.
"""

from typing import Dict, List

from rclpy.node import Node

from .params import declare


class StartGate:
    """``outputs``: key -> publisher (the key names its parameter); ``inputs``: the
    subscriptions of the joints' inputs; ``service``: the start service, for the texts."""

    def __init__(self, node: Node, outputs: Dict[str, object], inputs: List[object],
                 service: str) -> None:
        self.min_subscribers = {
            pub: declare(node, f'start_subscribers_{key}', 0,
                         f'subscriptions {key} must have matched before {service} succeeds '
                         '(the launcher sets the graph it starts)', 0, 64, read_only=True)
            for key, pub in outputs.items()}
        self.min_input_publishers = declare(
            node, 'start_publishers_inputs', 0,
            'publishers each joint input (coil command, or reference with ideal joints) must '
            f'have matched before {service} succeeds (the launcher sets 1)', 0, 64,
            read_only=True)
        self.node = node
        self.inputs = inputs

    def unmatched(self) -> List[str]:
        """Topics of the endpoints that DDS has not yet matched with every peer."""
        out = []
        for pub, least in self.min_subscribers.items():
            need = max(least, self.node.count_subscribers(pub.topic_name))
            if pub.get_subscription_count() < need:
                out.append(pub.topic_name)
        for sub in self.inputs:
            need = max(self.min_input_publishers, self.node.count_publishers(sub.topic_name))
            if sub.get_publisher_count() < need:
                out.append(sub.topic_name)
        return out
