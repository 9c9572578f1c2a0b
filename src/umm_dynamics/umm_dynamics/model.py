"""An underwater arm: a URDF read by Pinocchio plus a hydrodynamics YAML (one entry per link).

``load_arm(urdf, hydro_yaml)`` returns an :class:`Arm` whose ``inverse_dynamics`` is the
paper's step 1 (eq. 3): the torque P every joint needs for a motion in water. The numerical
kernel is :mod:`umm_dynamics.hydrodynamics`; this module parses, validates and packs.
File format: ``docs/arm_format.md``.
"""
from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from . import hydrodynamics as hd
from umm_common.config import ConfigError, Section, as_vector, check_array, load_yaml

EFFECTS = ("added_mass", "buoyancy", "gravity", "drag", "roll_drag")
_ADDED_FORMS = ("paper", "diagonal6", "none")
_DRAG_LAWS = {"none": hd.LAW_NONE, "linear": hd.LAW_LINEAR, "quadratic": hd.LAW_QUADRATIC}


@dataclass(frozen=True)
class LinkHydro:
    """Hydrodynamic data of one link, in that link's frame (SI units)."""

    link: str
    radius: float
    length: float
    axis: np.ndarray          # unit vector along the cylinder
    origin: np.ndarray        # start of the cylinder (the joint end)
    volume: float             # buoyant volume, m^3
    center_of_buoyancy: np.ndarray
    added_form: str           # paper | diagonal6 | none
    added_mass: float         # paper form: scalar Pi, kg
    added_inertia: np.ndarray  # paper form: 3x3 about the centre of buoyancy
    added_diagonal: np.ndarray  # diagonal6 form: [Xu, Yv, Zw, Kp, Mq, Nr] at the centre of buoyancy
    drag_law: str
    drag_coefficient: float   # quadratic: k* (dimensionless); linear: c (N s/m^2)
    roll_coefficient: float   # kL (dimensionless)
    segments: int             # 0 = closed form


@dataclass(frozen=True)
class Scale:
    """Multipliers of the hydrodynamic parameters (the simulator's plant uses 1.2)."""

    drag: float = 1.0
    added_mass: float = 1.0
    added_inertia: float = 1.0
    buoyancy: float = 1.0


class Arm:
    """n-joint underwater arm. Torques are output-shaft N m, in ``joint_names`` order."""

    def __init__(self, model: pin.Model, links: list, *, density: float, current,
                 effects: dict, tool_frame: str, source: str, scale: Scale = Scale(),
                 payload: tuple = (0.0, (0.0, 0.0, 0.0), 0.0)):
        self.model = model
        self.data = model.createData()
        self.links = list(links)
        self.density = float(density)
        self.current = np.asarray(current, dtype=float).copy()
        self.effects = dict(effects)
        self.tool_frame = tool_frame
        self.source = source
        self.scale = scale
        self.payload = payload
        self.joint_names = [model.names[i] for i in range(1, model.njoints)]
        self.n = len(self.joint_names)
        self._tool_fid = model.getFrameId(tool_frame)
        self._pack()

    # ------------------------------------------------------------------ packing
    def _pack(self) -> None:
        model, n = self.model, self.n
        data = model.createData()
        pin.computeJointJacobians(model, data, pin.neutral(model))
        parent = np.array([model.parents[i] - 1 for i in range(1, n + 1)], dtype=np.int64)
        jtype = np.zeros(n, dtype=np.int64)
        jR = np.zeros((n, 3, 3))
        jp = np.zeros((n, 3))
        S = np.zeros((n, 6))
        Ir = np.zeros((n, 6, 6))
        Ia = np.zeros((n, 6, 6))
        grav = np.zeros((n, 8))
        for i in range(1, n + 1):
            k = i - 1
            Jloc = np.asarray(pin.getJointJacobian(model, data, i, pin.LOCAL)).reshape(6, model.nv)
            S[k] = Jloc[:, model.joints[i].idx_v]
            jtype[k] = 0 if np.linalg.norm(S[k, 3:]) > 0.5 else 1
            jR[k] = model.jointPlacements[i].rotation
            jp[k] = model.jointPlacements[i].translation
            inertia = model.inertias[i]
            Ir[k] = inertia.matrix()
            grav[k, 0] = inertia.mass
            grav[k, 1:4] = inertia.lever
        # payload: a rigid point mass at the tool (known only to whoever builds the arm with it)
        pm, pc, pv = self.payload
        tool = model.frames[self._tool_fid]
        tj = tool.parentJoint - 1
        if pm > 0.0 or pv > 0.0:
            c_j = tool.placement.act(np.asarray(pc, dtype=float))
            Ir[tj] += pin.Inertia(pm, c_j, np.zeros((3, 3))).matrix()
            m0 = grav[tj, 0]
            grav[tj, 1:4] = (m0 * grav[tj, 1:4] + pm * c_j) / max(m0 + pm, 1e-300)
            grav[tj, 0] = m0 + pm
        buoy_v = np.zeros(n)
        buoy_m = np.zeros((n, 3))
        if pv > 0.0:
            buoy_v[tj] += pv
            buoy_m[tj] += pv * tool.placement.act(np.asarray(pc, dtype=float))
        rows = []
        sc = self.scale
        for h in self.links:
            fr = model.frames[model.getFrameId(h.link, pin.BODY)]
            j = fr.parentJoint - 1
            jMl = fr.placement
            Rl = jMl.rotation
            # buoyancy
            cb = jMl.act(h.center_of_buoyancy)
            buoy_v[j] += sc.buoyancy * h.volume
            buoy_m[j] += sc.buoyancy * h.volume * cb
            # added mass as a 6x6 inertia at the centre of buoyancy (link axes) moved to the joint
            Ic = np.zeros((6, 6))
            if h.added_form == "paper":
                Ic[:3, :3] = sc.added_mass * h.added_mass * np.eye(3)
                Ic[3:, 3:] = sc.added_inertia * h.added_inertia
            elif h.added_form == "diagonal6":
                d = h.added_diagonal
                Ic[:3, :3] = np.diag(sc.added_mass * d[:3])
                Ic[3:, 3:] = np.diag(sc.added_inertia * d[3:])
            cXj = pin.SE3(Rl, cb).inverse().toActionMatrix()
            Ia[j] += cXj.T @ Ic @ cXj
            # wetted cylinder in joint coordinates
            law = _DRAG_LAWS[h.drag_law]
            if law == hd.LAW_QUADRATIC:
                coef = self.density * h.drag_coefficient * h.radius  # 0.5 rho k (2 r)
            else:
                coef = h.drag_coefficient
            row = np.zeros(hd.C_SIZE)
            row[hd.C_JOINT] = j
            row[hd.C_OX:hd.C_OX + 3] = jMl.act(h.origin)
            row[hd.C_EX:hd.C_EX + 3] = Rl @ h.axis
            row[hd.C_LEN] = h.length
            row[hd.C_LAW] = law
            row[hd.C_COEF] = sc.drag * coef
            row[hd.C_ROLL] = sc.drag * math.pi * self.density * h.roll_coefficient * h.radius ** 4 * h.length
            row[hd.C_NSEG] = h.segments
            rows.append(row)
        for k in range(n):
            grav[k, 4] = self.density * buoy_v[k]
            grav[k, 5:8] = buoy_m[k] / buoy_v[k] if buoy_v[k] > 0 else 0.0
        env = np.concatenate([model.gravity.linear, self.current])
        cyl = np.array(rows) if rows else np.zeros((0, hd.C_SIZE))
        self.K = (parent, jtype, jR, jp, S, Ir, Ia, grav, cyl, env)
        self.weights = np.array([1.0,
                                 float(self.effects["added_mass"]), float(self.effects["gravity"]),
                                 float(self.effects["buoyancy"]), float(self.effects["drag"]),
                                 float(self.effects["roll_drag"])])
        tool = model.frames[self._tool_fid]
        self._tool_joint = tool.parentJoint - 1
        self._tool_point = np.array(tool.placement.translation, dtype=float)

    # ------------------------------------------------------------------ dynamics
    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """P: output-shaft torques for (q, qd, qdd) with every enabled effect (paper eq. 3)."""
        q, qd, qdd = self._args(q, qd, qdd)
        return hd.rnea(self.K, q, qd, qdd, self.weights)

    def _args(self, q, qd, qdd):
        """Fast path of check_array for the hot call: float64 vectors of length n, all finite."""
        n = self.n
        out = []
        for v in (q, qd, qdd):
            if not (type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (n,)):
                v = np.asarray(v, dtype=float)
            out.append(v)
        if not (out[0].shape == out[1].shape == out[2].shape == (n,) and hd.all_finite3(*out)):
            for name, v in zip(("q", "qd", "qdd"), out):
                check_array(name, v, n)
        return out

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) including added mass and added inertia (if enabled)."""
        return hd.mass_matrix(self.K, check_array("q", q, self.n), self.weights)

    def bias_torques(self, q, qd) -> np.ndarray:
        """inverse_dynamics(q, qd, 0): velocity, drag, gravity and buoyancy torques."""
        return hd.bias(self.K, check_array("q", q, self.n), check_array("qd", qd, self.n), self.weights)

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """qdd of the bare arm under joint torques tau: M(q) qdd = tau - b(q, qd)."""
        n = self.n
        return hd.forward_dynamics(self.K, check_array("q", q, n), check_array("qd", qd, n),
                                   check_array("tau", tau, n), self.weights, np.zeros(n))

    def breakdown(self, q, qd, qdd) -> dict:
        """P split into parts that sum to ``inverse_dynamics``: rigid_body (inertial and
        velocity terms of the dry arm), gravity, added_mass, buoyancy, drag (lateral strip
        theory) and roll_drag. Disabled effects give zeros."""
        n = self.n
        q, qd, qdd = (check_array(a, v, n) for a, v in (("q", q), ("qd", qd), ("qdd", qdd)))
        parts = {}
        for name, idx in (("rigid_body", hd.W_RIGID), ("added_mass", hd.W_ADDED),
                          ("gravity", hd.W_GRAVITY), ("buoyancy", hd.W_BUOYANCY),
                          ("drag", hd.W_DRAG), ("roll_drag", hd.W_ROLL)):
            w = np.zeros(hd.N_WEIGHTS)
            w[idx] = self.weights[idx]
            parts[name] = hd.rnea(self.K, q, qd, qdd, w)
        return parts

    def hydrodynamic_torques(self, q, qd, qdd) -> np.ndarray:
        """The part of P the water adds (eq. 3): added mass and added inertia, lateral drag and
        roll drag, i.e. what ``scaled(drag, added_mass, added_inertia)`` multiplies (the regressor
        of the online identification of the hydrodynamic scale, docs/observer.md)."""
        q, qd, qdd = self._args(q, qd, qdd)
        w = np.zeros(hd.N_WEIGHTS)
        for idx in (hd.W_ADDED, hd.W_DRAG, hd.W_ROLL):
            w[idx] = self.weights[idx]
        return hd.rnea(self.K, q, qd, qdd, w)

    # ------------------------------------------------------------------ kinematics
    @property
    def tool_joint_point(self) -> tuple:
        """(joint index, point in that joint's frame) of the tool point: what
        :meth:`tool_position` evaluates, for compiled callers (hd.point_position)."""
        return self._tool_joint, self._tool_point

    def tool_position(self, q) -> np.ndarray:
        """Tool point in the base frame (m)."""
        return hd.point_position(self.K, check_array("q", q, self.n), self._tool_joint, self._tool_point)

    def tool_jacobian(self, q) -> np.ndarray:
        """3 x n Jacobian of the tool position in the base frame (Pinocchio)."""
        q = check_array("q", q, self.n)
        J = pin.computeFrameJacobian(self.model, self.data, q, self._tool_fid, pin.LOCAL_WORLD_ALIGNED)
        return np.asarray(J).reshape(6, self.n)[:3, :].copy()

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.array(self.model.lowerPositionLimit), np.array(self.model.upperPositionLimit))

    # ------------------------------------------------------------------ variants
    def scaled(self, drag: float = 1.0, added_mass: float = 1.0, added_inertia: float = 1.0,
               buoyancy: float = 1.0) -> "Arm":
        """The same arm with hydrodynamic parameters multiplied (relative to this arm's file
        values): the simulator's plant uses ``arm.scaled(1.2, 1.2, 1.2)``."""
        return self._copy(scale=Scale(drag, added_mass, added_inertia, buoyancy))

    def with_payload(self, mass: float, center=(0.0, 0.0, 0.0), volume: float = 0.0) -> "Arm":
        """The same arm carrying a rigid point payload at the tool frame (offset ``center``)."""
        if not (mass >= 0.0 and volume >= 0.0):
            raise ValueError(f"payload: mass and volume must be >= 0, got {mass}, {volume}")
        return self._copy(payload=(float(mass), tuple(float(c) for c in center), float(volume)))

    def with_options(self, *, segments: int | None = None, effects: dict | None = None,
                     current=None) -> "Arm":
        """Copy with another drag integration (``segments``: 0 = closed form, N = paper's N
        segments), effects switched, or another uniform water current (base frame, m/s)."""
        links = self.links
        if segments is not None:
            if segments < 0:
                raise ValueError(f"segments must be >= 0, got {segments}")
            links = [replace(h, segments=int(segments)) for h in links]
        eff = dict(self.effects)
        for k, v in (effects or {}).items():
            if k not in EFFECTS:
                raise KeyError(f"unknown effect {k!r} (known: {', '.join(EFFECTS)})")
            eff[k] = bool(v)
        return self._copy(links=links, effects=eff,
                          current=self.current if current is None else np.asarray(current, float))

    def _copy(self, **kw) -> "Arm":
        args = dict(links=self.links, density=self.density, current=self.current, effects=self.effects,
                    tool_frame=self.tool_frame, source=self.source, scale=self.scale, payload=self.payload)
        args.update(kw)
        return Arm(self.model, **args)

    def __repr__(self) -> str:
        return f"Arm({self.source}, joints={self.joint_names})"


# ====================================================================== loading
def load_arm(urdf_path: str, hydro_path: str) -> Arm:
    """Read an arm: URDF (rigid bodies, via Pinocchio) plus its hydrodynamics YAML.
    Every problem is a :class:`ConfigError` naming file, link and field; among them a moving
    link without mass or with a rotational inertia that is not positive definite, and a mass
    matrix (with added mass) at q = 0 that is not symmetric positive definite."""
    urdf_path, hydro_path = os.fspath(urdf_path), os.fspath(hydro_path)
    urdf_links = _check_urdf(urdf_path)
    try:
        model = pin.buildModelFromUrdf(urdf_path)
    except Exception as exc:  # pinocchio raises plain RuntimeError/ValueError
        raise ConfigError(urdf_path, "", f"Pinocchio cannot read it: {exc}") from None
    for i in range(1, model.njoints):
        if model.joints[i].nq != 1 or model.joints[i].nv != 1:
            raise ConfigError(urdf_path, f"joint {model.names[i]}",
                              f"type {model.joints[i].shortname()} is not supported: "
                              "use revolute or prismatic joints (a continuous joint: give it limits)")
    if model.njoints < 2:
        raise ConfigError(urdf_path, "", "the URDF has no moving joint")
    _check_moving_bodies(model, urdf_path)

    data = load_yaml(hydro_path)
    top = Section(data, hydro_path)
    water = top.section("water")
    density = water.float("density", 1000.0, min=0.0, strict=True)
    current = water.vector("current", 3, [0.0, 0.0, 0.0])
    water.done()
    eff = top.section("effects")
    effects = {k: eff.bool(k, True) for k in EFFECTS}
    eff.done()
    integ = top.section("drag_integration")
    method = integ.str("method", "closed_form", choices=("closed_form", "segments"))
    segments = integ.int("segments", 10, min=1)
    integ.done()
    default_segments = 0 if method == "closed_form" else segments

    # which links move (and so need an entry): body frames on a moving joint
    moving = {}
    for fr in model.frames:
        if fr.type == pin.FrameType.BODY and fr.parentJoint > 0:
            moving[fr.name] = fr
    links_sec = top.section("links", required=True)
    names = links_sec.keys()
    for name in names:
        if name not in urdf_links:
            raise ConfigError(hydro_path, f"links.{name}", f"no link of this name in {urdf_path}")
        if name not in moving:
            raise ConfigError(hydro_path, f"links.{name}", "this link does not move (fixed to the base)")
    for name, fr in moving.items():
        if name not in names and urdf_links[name] > 0.0:
            raise ConfigError(hydro_path, f"links.{name}",
                              f"missing: link '{name}' of {urdf_path} has mass {urdf_links[name]} kg "
                              "and needs a hydrodynamics entry")
    links = [_parse_link(links_sec.section(name), name, density, default_segments, urdf_links[name])
             for name in names]
    links_sec.done()
    tool = top.section("tool")
    last_body = [fr.name for fr in model.frames if fr.type == pin.FrameType.BODY][-1]
    tool_frame = tool.str("frame", last_body)
    if not model.existFrame(tool_frame):
        raise ConfigError(hydro_path, "tool.frame", f"no frame '{tool_frame}' in {urdf_path}")
    tool.done()
    top.done()
    arm = Arm(model, links, density=density, current=current, effects=effects,
              tool_frame=tool_frame, source=f"{urdf_path} + {hydro_path}")
    _check_mass_matrix(arm, urdf_path, hydro_path)
    return arm


def _child_links(path: str) -> dict:
    """{joint name: child link name} of the URDF (already parsed once by _check_urdf)."""
    out = {}
    for joint in ET.parse(path).getroot().findall("joint"):
        child = joint.find("child")
        if child is not None:
            out[joint.get("name", "?")] = child.get("link", "?")
    return out


def _check_moving_bodies(model: pin.Model, urdf_path: str) -> None:
    """Every body a moving joint carries (its child link plus the links fixed to that link,
    which Pinocchio merges into it) needs mass > 0 and a positive definite rotational inertia
    about its centre of mass: otherwise the mass matrix is singular (or nearly), and forward
    dynamics, the simulator's plant and the observers divide by it. ConfigError names the
    URDF, the child link and the field."""
    child = _child_links(urdf_path)
    for i in range(1, model.njoints):
        joint = model.names[i]
        link = child.get(joint, joint)
        body = model.inertias[i]
        mass = float(body.mass)
        if not (mass > 0.0 and math.isfinite(mass)):
            raise ConfigError(urdf_path, f"link {link}: inertial.mass",
                              f"must be > 0, got {mass}: link '{link}' is moved by joint '{joint}', and a "
                              "moving link without mass makes the mass matrix singular")
        Ic = np.asarray(body.inertia, dtype=float)
        ev = np.linalg.eigvalsh(0.5 * (Ic + Ic.T)) if np.all(np.isfinite(Ic)) else np.array([math.nan])
        if not ev.min() > 0.0:
            raise ConfigError(urdf_path, f"link {link}: inertial.inertia",
                              f"must be positive definite for link '{link}', moved by joint '{joint}' "
                              f"(about the centre of mass, with the links fixed to it), eigenvalues {ev}")


def _check_mass_matrix(arm: "Arm", urdf_path: str, hydro_path: str) -> None:
    """The arm's mass matrix (rigid plus added mass, as enabled) at q = 0 must be symmetric
    positive definite: the last line of defence behind the per-link checks."""
    M = arm.mass_matrix(np.zeros(arm.n))
    where = f"mass matrix at q = 0 (rigid bodies plus the added mass of {hydro_path})"
    if not np.all(np.isfinite(M)):
        raise ConfigError(urdf_path, where, f"is not finite: {M.tolist()}")
    scale = float(np.max(np.abs(M)))
    asym = float(np.max(np.abs(M - M.T)))
    if not asym <= 1e-9 * scale:
        raise ConfigError(urdf_path, where, f"is not symmetric (max |M - M^T| = {asym:.3g}, max |M| = {scale:.3g})")
    ev = np.linalg.eigvalsh(0.5 * (M + M.T))
    if not ev.min() > 0.0:
        j = int(np.argmin(np.diag(M)))
        raise ConfigError(urdf_path, where,
                          f"is not positive definite, eigenvalues {ev} (smallest diagonal entry: joint "
                          f"'{arm.joint_names[j]}', {M[j, j]:.3g})")


def _parse_link(s: Section, name: str, density: float, default_segments: int, mass: float) -> LinkHydro:
    f = s.file
    cyl = s.section("cylinder", required=True)
    radius = cyl.float("radius", min=0.0, strict=True)
    length = cyl.float("length", min=0.0, strict=True)
    axis = cyl.vector("axis", 3)
    norm = float(np.linalg.norm(axis))
    if norm < 1e-9:
        raise ConfigError(f, cyl.field("axis"), "must be a non-zero vector")
    axis = axis / norm
    origin = cyl.vector("origin", 3, [0.0, 0.0, 0.0])
    cyl.done()
    center = origin + 0.5 * length * axis

    buoy = s.section("buoyancy")
    if buoy.has("volume") and isinstance(buoy.data["volume"], str):
        if buoy.str("volume", choices=("neutral", "cylinder")) == "neutral":
            volume = mass / density
        else:
            volume = math.pi * radius ** 2 * length
    else:
        volume = buoy.float("volume", math.pi * radius ** 2 * length, min=0.0)
    cob = buoy.vector("center", 3, list(center))
    buoy.done()

    am = s.section("added_mass")
    form = am.str("form", "diagonal6", choices=_ADDED_FORMS)
    added_mass, added_inertia, diag = 0.0, np.zeros((3, 3)), np.zeros(6)
    if form == "paper":
        added_mass = am.float("mass", min=0.0)
        added_inertia = _inertia(am, "inertia")
    elif form == "diagonal6":
        if am.has("diagonal"):
            diag = am.vector("diagonal", 6, min=0.0)
        else:
            diag = _cylinder_added_diagonal(density, radius, length, axis, f, am.field("diagonal"))
    am.done()

    dr = s.section("drag")
    law = dr.str("law", "quadratic", choices=tuple(_DRAG_LAWS))
    coef = dr.float("coefficient", 1.0 if law == "quadratic" else 0.0, min=0.0)
    roll = dr.float("roll_coefficient", 0.0, min=0.0)
    segs = dr.raw("segments", default_segments)
    if segs == "closed_form":
        segs = 0
    if isinstance(segs, bool) or not isinstance(segs, int) or segs < 0:
        raise ConfigError(f, dr.field("segments"), f"must be 'closed_form' or an integer >= 1, got {segs!r}")
    dr.done()
    s.done()
    return LinkHydro(link=name, radius=radius, length=length, axis=axis, origin=origin, volume=volume,
                     center_of_buoyancy=cob, added_form=form, added_mass=added_mass,
                     added_inertia=added_inertia, added_diagonal=diag, drag_law=law,
                     drag_coefficient=coef, roll_coefficient=roll, segments=int(segs))


def _inertia(s: Section, key: str) -> np.ndarray:
    """A 3x3 symmetric positive semi-definite tensor from [ixx, iyy, izz] or a 3x3 list."""
    raw = s.raw(key)
    field = s.field(key)
    if isinstance(raw, list) and raw and isinstance(raw[0], list):
        rows = [as_vector(r, s.file, field, 3) for r in raw]
        if len(rows) != 3:
            raise ConfigError(s.file, field, "must be [ixx, iyy, izz] or a 3x3 matrix")
        T = np.array(rows)
    else:
        T = np.diag(as_vector(raw, s.file, field, 3))
    if not np.allclose(T, T.T, atol=1e-12):
        raise ConfigError(s.file, field, "must be symmetric")
    ev = np.linalg.eigvalsh(T)
    if ev.min() < -1e-12 * max(1.0, ev.max()):
        raise ConfigError(s.file, field, f"must be positive semi-definite, eigenvalues {ev}")
    return T


def _cylinder_added_diagonal(rho, r, l, axis, file, field) -> np.ndarray:
    """Strip-theory added mass of a slender cylinder about its centre, link axes:
    rho pi r^2 l across the axis, 0 along it; rotation across the axis rho pi r^2 l^3/12."""
    k = int(np.argmax(np.abs(axis)))
    if abs(abs(axis[k]) - 1.0) > 1e-9:
        raise ConfigError(file, field, "the cylinder axis is not along a link axis: give the 6 values explicitly")
    ma = rho * math.pi * r ** 2 * l
    ia = ma * l ** 2 / 12.0
    d = np.array([ma, ma, ma, ia, ia, ia])
    d[k] = 0.0
    d[3 + k] = 0.0
    return d


def _check_urdf(path: str) -> dict:
    """Validate the URDF's inertials (names file, link and field); return {link: mass}."""
    if not os.path.isfile(path):
        raise ConfigError(path, "", "file not found")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(path, "", f"not valid XML: {exc}") from None
    masses = {}
    for link in root.findall("link"):
        name = link.get("name", "?")
        inertial = link.find("inertial")
        if inertial is None:
            masses[name] = 0.0
            continue
        m_el = inertial.find("mass")
        try:
            m = float(m_el.get("value")) if m_el is not None else 0.0
        except (TypeError, ValueError):
            raise ConfigError(path, f"link {name}: inertial.mass", "must be a number") from None
        if not (m >= 0.0) or not math.isfinite(m):
            raise ConfigError(path, f"link {name}: inertial.mass", f"must be >= 0, got {m}")
        masses[name] = m
        i_el = inertial.find("inertia")
        if i_el is not None and m > 0.0:
            try:
                v = {k: float(i_el.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
            except ValueError:
                raise ConfigError(path, f"link {name}: inertial.inertia", "values must be numbers") from None
            I = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                          [v["ixz"], v["iyz"], v["izz"]]])
            ev = np.linalg.eigvalsh(I)
            if ev.min() <= 0.0:
                raise ConfigError(path, f"link {name}: inertial.inertia",
                                  f"must be positive definite, eigenvalues {ev}")
    return masses
