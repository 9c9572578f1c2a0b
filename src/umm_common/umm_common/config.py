"""The one parameter loader of umm: YAML files in, validated plain values out.

Every configuration file of the project (arm hydrodynamics, drives, scenarios, node
parameter files) is read through :func:`load_yaml` and checked with a :class:`Section`, so
every error has the same shape::

    ConfigError: config/paper_arm_hydro.yaml: links.link2.radius: must be > 0, got -0.05

File, dotted field path, what is wrong. Nothing here imports rclpy.
"""
from __future__ import annotations

import math
import os
from typing import Any, Iterable, Sequence

import numpy as np
import yaml


class ConfigError(ValueError):
    """A configuration value is missing, unknown, malformed or out of range."""

    def __init__(self, file: str, field: str, message: str):
        self.file = str(file)
        self.field = field
        self.message = message
        super().__init__(f"{self.file}: {field}: {message}" if field else f"{self.file}: {message}")


#: libyaml's loader where PyYAML has it (~10x faster than the pure-Python one, same documents)
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def safe_load(stream):
    """yaml.safe_load through libyaml when it is there: the one YAML parser of the project."""
    return yaml.load(stream, Loader=_LOADER)


def load_yaml(path: str | os.PathLike) -> dict:
    """Read a YAML mapping; a missing file, a parse error or a non-mapping is a ConfigError."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ConfigError(path, "", "file not found")
    try:
        with open(path, "r", encoding="utf-8") as f:
            data = safe_load(f)
    except (yaml.YAMLError, UnicodeError) as exc:
        raise ConfigError(path, "", f"not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, "", f"top level must be a mapping, got {type(data).__name__}")
    return data


class Section:
    """A mapping being validated: typed getters that name file and field on error.

    ``s = Section(data, file, "links.link2")``; ``s.float("radius", min=0, strict=True)``;
    call :meth:`done` at the end to reject keys nobody asked for (typos must not pass
    silently).
    """

    def __init__(self, data: Any, file: str, path: str = ""):
        self.file = str(file)
        self.path = path
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(self.file, path or "<top>", f"must be a mapping, got {type(data).__name__}")
        self.data = data
        self._seen: set[str] = set()

    # -- helpers -----------------------------------------------------------
    def field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(self.file, self.field(key), message)

    def has(self, key: str) -> bool:
        return key in self.data

    def keys(self) -> list[str]:
        return list(self.data.keys())

    def _get(self, key: str, default: Any, required: bool) -> Any:
        self._seen.add(key)
        if key not in self.data or self.data[key] is None:
            if required and default is _REQUIRED:
                raise self.error(key, "missing (required)")
            return default
        return self.data[key]

    # -- typed getters -----------------------------------------------------
    def section(self, key: str, required: bool = False) -> "Section":
        raw = self._get(key, _REQUIRED if required else {}, True)
        return Section(raw, self.file, self.field(key))

    def float(self, key: str, default: Any = None, *, min: float | None = None,
              max: float | None = None, strict: bool = False) -> float:
        raw = self._get(key, _REQUIRED if default is None else default, True)
        value = _as_float(raw, self, key)
        _check_range(value, self, key, min, max, strict)
        return value

    def int(self, key: str, default: Any = None, *, min: int | None = None,
            max: int | None = None) -> int:
        raw = self._get(key, _REQUIRED if default is None else default, True)
        if isinstance(raw, bool) or not isinstance(raw, (int, np.integer)):
            raise self.error(key, f"must be an integer, got {raw!r}")
        _check_range(int(raw), self, key, min, max, False)
        return int(raw)

    def bool(self, key: str, default: Any = None) -> bool:
        raw = self._get(key, _REQUIRED if default is None else default, True)
        if not isinstance(raw, bool):
            raise self.error(key, f"must be true or false, got {raw!r}")
        return raw

    def str(self, key: str, default: Any = None, *, choices: Iterable[str] | None = None) -> str:
        raw = self._get(key, _REQUIRED if default is None else default, True)
        if not isinstance(raw, str):
            raise self.error(key, f"must be a string, got {raw!r}")
        if choices is not None and raw not in choices:
            raise self.error(key, f"must be one of {sorted(choices)}, got {raw!r}")
        return raw

    def vector(self, key: str, length: int | None = None, default: Any = None, *,
               min: float | None = None, strict: bool = False) -> np.ndarray:
        raw = self._get(key, _REQUIRED if default is None else default, True)
        return as_vector(raw, self.file, self.field(key), length, min=min, strict=strict)

    def file_path(self, key: str, default: Any = None) -> str:
        """A file path, resolved with :func:`resolve_path`."""
        return resolve_path(self.str(key, default))

    def list(self, key: str, default: Any = None) -> list:
        raw = self._get(key, _REQUIRED if default is None else default, True)
        if not isinstance(raw, list):
            raise self.error(key, f"must be a list, got {raw!r}")
        return raw

    def raw(self, key: str, default: Any = None) -> Any:
        return self._get(key, _REQUIRED if default is None else default, True)

    def done(self) -> None:
        """Reject keys that were never read: an unknown key is an error, not a no-op."""
        unknown = [k for k in self.data if k not in self._seen]
        if unknown:
            raise self.error(str(unknown[0]), "unknown key"
                             + (f" (known here: {', '.join(sorted(self._seen))})" if self._seen else ""))


def as_section(values: "Section | dict", label: str) -> Section:
    """``validate_parameters`` accepts a Section (from a file) or a plain dict (tests, code)."""
    return values if isinstance(values, Section) else Section(values, label)


class _Required:
    def __repr__(self) -> str:
        return "<required>"


_REQUIRED = _Required()


def _as_float(raw: Any, s: Section, key: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float, np.floating, np.integer)):
        raise s.error(key, f"must be a number, got {raw!r}")
    value = float(raw)
    if not math.isfinite(value):
        raise s.error(key, f"must be finite, got {raw!r}")
    return value


def _check_range(value: float, s: Section, key: str, lo, hi, strict: bool) -> None:
    if lo is not None:
        if strict and not value > lo:
            raise s.error(key, f"must be > {lo}, got {value}")
        if not strict and not value >= lo:
            raise s.error(key, f"must be >= {lo}, got {value}")
    if hi is not None and not value <= hi:
        raise s.error(key, f"must be <= {hi}, got {value}")


def as_vector(raw: Any, file: str, field: str, length: int | None = None, *,
              min: float | None = None, strict: bool = False) -> np.ndarray:
    """A finite float vector (optionally of a fixed length and bounded below), or ConfigError."""
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        raw = [raw]
    if not isinstance(raw, (list, tuple, np.ndarray)):
        raise ConfigError(file, field, f"must be a list of numbers, got {raw!r}")
    try:
        arr = np.array(raw, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(file, field, f"must be a list of numbers, got {raw!r}") from None
    if arr.ndim != 1:
        raise ConfigError(file, field, f"must be a flat list of numbers, got {raw!r}")
    if length is not None and arr.shape[0] != length:
        raise ConfigError(file, field, f"must have {length} elements, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(file, field, f"must be finite, got {raw!r}")
    if min is not None:
        bad = arr <= min if strict else arr < min
        if np.any(bad):
            raise ConfigError(file, field, f"must be {'>' if strict else '>='} {min}, got {arr[bad][0]}")
    return arr


def all_finite(values) -> bool:
    """Every value a finite number: an ndarray of any shape, or any iterable of numbers (a
    message's array.array); anything not a number is not finite. math.isfinite per value,
    ~4x cheaper than NumPy's reduction on the 3-6 values of a joint vector (the per-state checks
    of messages, observers and controller)."""
    if isinstance(values, np.ndarray):
        values = values.ravel().tolist()
    try:
        return all(map(math.isfinite, values))
    except TypeError:
        return False


def check_array(name: str, value: Any, length: int) -> np.ndarray:
    """Runtime argument check for the numeric API: a finite float vector of ``length``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (length,):
        raise ValueError(f"{name}: expected an array of shape ({length},), got shape {arr.shape}")
    if not all_finite(arr):
        raise ValueError(f"{name}: contains non-finite values {arr}")
    return arr


def share_directory() -> str | None:
    """The installed copy of the repository's ``config/`` lives in ``share/umm_common/``
    (``setup.py`` data_files): found through the ament index (``AMENT_PREFIX_PATH``), as
    ``ros2 run`` finds packages. None when umm_common is not installed (tests from src/)."""
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix and os.path.isfile(os.path.join(prefix, "share", "ament_index", "resource_index",
                                                  "packages", "umm_common")):
            return os.path.join(prefix, "share", "umm_common")
    return None


def resolve_path(path: str, relative_to: str | None = None) -> str:
    """Resolve a configuration path. Absolute stays. Relative (``config/paper_arm.urdf``) is
    taken against ``relative_to`` if given (the directory of the file that names it); else
    against ``$UMM_ROOT`` (the repository) if set, else the current directory when the file
    exists there, else the installed share directory of umm_common (so ``ros2 run`` finds the
    shipped files from any directory with only ``install/setup.bash`` sourced)."""
    path = os.path.expanduser(path)
    if os.path.isabs(path):
        return path
    if relative_to is not None:
        return os.path.normpath(os.path.join(relative_to, path))
    root = os.environ.get("UMM_ROOT")
    if root:
        return os.path.normpath(os.path.join(root, path))
    here = os.path.normpath(os.path.join(os.getcwd(), path))
    if os.path.exists(here):
        return here
    share = share_directory()
    if share is not None and os.path.exists(os.path.join(share, path)):
        return os.path.normpath(os.path.join(share, path))
    return here


def ros_parameters(path: str, node_name: str) -> Section:
    """The ``ros__parameters`` of ``node_name`` (or of ``/**``) in a ROS 2 parameter file,
    as a Section, for validating a parameter file before anything starts."""
    data = load_yaml(path)
    merged: dict = {}
    found = False
    for key in ("/**", node_name, "/" + node_name):
        if key in data:
            entry = data[key]
            if not isinstance(entry, dict) or "ros__parameters" not in entry:
                raise ConfigError(path, key, "must hold a 'ros__parameters' mapping")
            if not isinstance(entry["ros__parameters"], dict):
                raise ConfigError(path, f"{key}.ros__parameters", "must be a mapping")
            merged.update(entry["ros__parameters"])
            found = True
    if not found:
        raise ConfigError(path, node_name, "no 'ros__parameters' for this node (nor for '/**')")
    return Section(merged, path, f"{node_name}.ros__parameters")


def sequence_of_names(raw: Sequence[Any], file: str, field: str) -> list[str]:
    if not isinstance(raw, (list, tuple)) or not all(isinstance(x, str) and x for x in raw):
        raise ConfigError(file, field, f"must be a list of non-empty names, got {raw!r}")
    if len(set(raw)) != len(raw):
        raise ConfigError(file, field, f"names must be unique, got {list(raw)}")
    return list(raw)
