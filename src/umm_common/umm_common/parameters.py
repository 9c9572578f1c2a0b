"""One declarative parameter table per node: name, type, default, range or choices,
description, read-only. No rclpy here (:mod:`umm_common.runtime` turns a table into rclpy
``ParameterDescriptor``s and a validating ``ros2 param set`` callback).

Modelled on generate_parameter_library's YAML: the table is the single place a node's
parameters are written. From it come

- the defaults (``table.defaults()``), declared on the node;
- the validation of a parameter file plus overrides (``table.validate(section)``), with the
  project's one error format (file, field, what is wrong), unknown keys rejected;
- the core's dataclass (``table.build(ObserverParams, values)``): a parameter that sets a
  field of a core dataclass says so with ``target=(Class, "field")`` and takes its default
  from that dataclass, so the paper's values are written once, in the core;
- the descriptors ``ros2 param describe`` shows, and which parameters are safe to change while
  running (``read_only=False``: gains, thresholds); everything else is read-only.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from umm_common.config import ConfigError, Section, as_section, resolve_path

_UNSET = object()


@dataclass(frozen=True)
class Param:
    """One parameter. ``kind``: float | int | bool | str | path | strings (list of names)
    | floats (list of numbers); inferred from the default when not given. ``min``/``max``
    bound numbers (``above``: strictly greater than ``min``); ``choices`` bound strings."""

    name: str
    description: str
    default: Any = _UNSET
    target: tuple | None = None          # (dataclass, field): default from there, built by build()
    kind: str | None = None
    min: float | None = None
    max: float | None = None
    above: bool = False
    choices: tuple | None = None
    read_only: bool = True
    optional: bool = False               # path: "" allowed (means "not given")

    def resolved_default(self) -> Any:
        if self.default is not _UNSET:
            return self.default
        if self.target is None:
            raise ValueError(f"parameter {self.name}: no default and no target")
        cls, fname = self.target
        f = {x.name: x for x in dataclasses.fields(cls)}[fname]
        if f.default is not dataclasses.MISSING:
            return f.default
        if f.default_factory is not dataclasses.MISSING:     # pragma: no cover (no such field yet)
            return f.default_factory()
        raise ValueError(f"parameter {self.name}: {cls.__name__}.{fname} has no default")

    def resolved_kind(self) -> str:
        if self.kind:
            return self.kind
        d = self.resolved_default()
        if isinstance(d, bool):
            return "bool"
        if isinstance(d, int):
            return "int"
        if isinstance(d, float):
            return "float"
        if isinstance(d, str):
            return "str"
        if isinstance(d, (list, tuple)):
            return "floats" if d and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in d) \
                else "strings"
        raise ValueError(f"parameter {self.name}: cannot infer the type of {d!r}")

    def constraints(self) -> str:
        """The range or choices as text (``additional_constraints`` of the descriptor)."""
        parts = []
        if self.choices:
            parts.append("one of: " + ", ".join(self.choices))
        if self.min is not None:
            parts.append(f"{'>' if self.above else '>='} {self.min:g}")
        if self.max is not None:
            parts.append(f"<= {self.max:g}")
        if self.resolved_kind() == "path":
            parts.append("file path: absolute, or relative to $UMM_ROOT / the current directory / "
                         "share/umm_common" + (" ('' = not given)" if self.optional else ""))
        return "; ".join(parts)

    def check(self, s: Section) -> Any:
        """The validated value of this parameter in ``s`` (default when absent)."""
        kind = self.resolved_kind()
        d = self.resolved_default()
        if kind == "float":
            return s.float(self.name, float(d), min=self.min, max=self.max, strict=self.above)
        if kind == "int":
            return s.int(self.name, d, min=self.min, max=self.max)
        if kind == "bool":
            return s.bool(self.name, d)
        if kind == "str":
            return s.str(self.name, d, choices=self.choices)
        if kind == "path":
            v = s.str(self.name, d)
            if not v:
                if self.optional:
                    return ""
                raise s.error(self.name, "must name a file")
            import os
            path = resolve_path(v)
            if not os.path.isfile(path):
                raise s.error(self.name, f"{'not a file' if os.path.exists(path) else 'file not found'}: {path}")
            return path
        if kind == "strings":
            raw = s.list(self.name, list(d))
            if not all(isinstance(x, str) for x in raw):
                raise s.error(self.name, f"must be a list of strings, got {raw!r}")
            if len(set(x for x in raw if x)) != len([x for x in raw if x]):
                raise s.error(self.name, f"names must be unique, got {raw!r}")
            return [x for x in raw if x]
        if kind == "floats":
            return s.vector(self.name, None, list(d)).tolist()
        raise ValueError(f"parameter {self.name}: unknown kind {kind!r}")


class ParameterTable:
    """The parameters of one node, in declaration order."""

    #: rclpy's own parameter, present on every node; accepted and passed through
    BUILTIN = ("use_sim_time",)
    #: the managed nodes' own parameters (umm_common.lifecycle), not in the nodes' tables:
    #: ``autostart`` (bool) and ``realtime_priority`` (int 0-99, SCHED_FIFO of the process)
    LIFECYCLE = ("autostart", "realtime_priority")

    def __init__(self, node: str, *params: Param):
        self.node = node
        self.params = {p.name: p for p in params}
        if len(self.params) != len(params):
            raise ValueError(f"{node}: duplicate parameter names")

    def __iter__(self):
        return iter(self.params.values())

    def __contains__(self, name: str) -> bool:
        return name in self.params

    def defaults(self) -> dict:
        return {p.name: p.resolved_default() for p in self}

    def validate(self, values: "Section | dict", label: str | None = None) -> dict:
        """Every parameter's validated value (file paths resolved); ConfigError naming the
        file and field for a bad value or an unknown key."""
        s = as_section(values, label or f"{self.node} parameters")
        out = {p.name: p.check(s) for p in self}
        for b in self.BUILTIN + self.LIFECYCLE:
            if b in self.LIFECYCLE and not s.has(b):
                continue
            out[b] = s.raw(b, False)
            if b == "realtime_priority":
                if isinstance(out[b], bool) or not isinstance(out[b], int) or not 0 <= out[b] <= 99:
                    raise s.error(b, f"must be an integer 0 (normal scheduling) to 99 (SCHED_FIFO), got {out[b]!r}")
            elif not isinstance(out[b], bool):
                raise s.error(b, f"must be true or false, got {out[b]!r}")
        s.done()
        return out

    def check_one(self, name: str, value: Any, label: str = "ros2 param set") -> Any:
        """Validate one new value of a running node's parameter (ConfigError if bad)."""
        if name not in self.params:
            raise ConfigError(label, name, f"unknown parameter of {self.node}")
        return self.params[name].check(Section({name: value}, label))

    def mutable(self) -> list:
        return [p.name for p in self if not p.read_only]

    def build(self, cls, values: dict, **extra):
        """The dataclass ``cls`` from the validated ``values`` of the parameters that target it."""
        kwargs = {p.target[1]: values[p.name] for p in self if p.target is not None and p.target[0] is cls}
        kwargs.update(extra)
        return cls(**kwargs)

    def markdown(self) -> str:
        """The table as markdown (docs): name, type, default, constraints, runtime-settable."""
        rows = ["| parameter | type | default | constraints | set at runtime | description |",
                "|---|---|---|---|---|---|"]
        for p in self:
            d = p.resolved_default()
            text = f"{d:g}" if isinstance(d, float) and math.isfinite(d) else repr(d)
            rows.append(f"| `{p.name}` | {p.resolved_kind()} | `{text}` | {p.constraints()} | "
                        f"{'yes' if not p.read_only else 'no'} | {p.description} |")
        return "\n".join(rows)
