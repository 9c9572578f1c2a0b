"""/diagnostics statuses (diagnostic_msgs), shared by every umm node."""
from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from .messages import ns_to_stamp

OK, WARN, ERROR, STALE = (bytes([0]), bytes([1]), bytes([2]), bytes([3]))
LEVELS = (OK, WARN, ERROR)


def status_prefix(node) -> str:
    """``<node>`` for a node in the root namespace, ``<ns>/<node>`` in a namespace, so two
    stacks on one /diagnostics stay apart."""
    ns = node.get_namespace().strip("/")
    return f"{ns}/{node.get_name()}" if ns else node.get_name()


def diagnostic_status(node_name: str, task: str, level: bytes, message: str, hardware_id: str = "",
                      values: dict | None = None) -> DiagnosticStatus:
    st = DiagnosticStatus()
    st.level = level
    st.name = f"{node_name}: {task}"
    st.message = message
    st.hardware_id = hardware_id or node_name
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in (values or {}).items()]
    return st


def diagnostic_array(stamp_ns: int, statuses) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.status = list(statuses)
    return msg


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)
