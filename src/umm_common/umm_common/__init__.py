"""umm_common: what every umm node shares.

- ``config``: the one YAML loader and validator (file, field, what is wrong); path resolution
- ``parameters``: the declarative parameter table of a node (defaults, ranges, descriptions)
- ``modes``: the controller modes
- ``topics``: topic names and QoS profiles of the topic contract
- ``messages``: messages <-> arrays (validated, joint names reordered)
- ``diagnostics``: /diagnostics statuses
- ``runtime``: rclpy init, parameter declaration, executor, spin, shutdown

``config``, ``parameters`` and ``modes`` import no rclpy (the cores use them).
"""
