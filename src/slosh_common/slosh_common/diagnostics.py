"""One DiagnosticStatus per node on /diagnostics."""
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from slosh_common import qos, topics


class Diagnostics:
    """Publishes one DiagnosticStatus on /diagnostics."""

    OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR,
                              DiagnosticStatus.STALE)

    def __init__(self, node, name, hardware_id):
        self.node = node
        self.name = name
        self.hardware_id = hardware_id
        self.publisher = qos.publisher(node, topics.DIAGNOSTICS)

    def publish(self, level, message, values):
        status = DiagnosticStatus(level=level, name=self.name, message=message,
                                  hardware_id=self.hardware_id,
                                  values=[KeyValue(key=str(k), value=_text(v))
                                          for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(array)


def _text(value):
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)
