"""One diagnostic_msgs/DiagnosticArray with one status: how every tuna node reports."""

from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR


def status_array(stamp, name: str, message: str, values: Mapping[str, object],
                 level: bytes = OK, hardware_id: str = '') -> DiagnosticArray:
    """A DiagnosticArray stamped ``stamp`` holding the status ``name`` with ``values``."""
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    st = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id)
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    arr.status = [st]
    return arr
