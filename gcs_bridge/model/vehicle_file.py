"""Vehicle files (`configs/vehicles/*.toml`, format in docs/vehicle-file.md) -> validated, frozen parameters.

Every failure raises `VehicleFileError` with one sentence that names the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NoReturn, overload

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.model.dynamics import (
    DOF_NAMES,
    VehicleModel,
    inertia_about_origin,
    inertia_tensor,
    rigid_body_mass_matrix,
)

Array = NDArray[np.float64]

VEHICLE_KINDS = ("rov", "surface_vessel", "hovercraft", "airship")
#: ArduSub's frames, in FRAME_CONFIG order (ArduSub Parameters.cpp); "custom" = the vehicle file's own layout
ARDUSUB_FRAMES = ("bluerov1", "vectored", "vectored_6dof", "vectored_6dof_90", "simplerov_3", "simplerov_4",
                  "simplerov_5", "custom")
CONTROLLER_KINDS = ("transformed", "classical")
ANTI_WINDUP_MODES = ("conditional", "none")


class VehicleFileError(ValueError):
    """A vehicle file is unreadable or invalid; the message names the file and the key."""


@dataclass(frozen=True, eq=False)
class ThrusterParams:
    name: str
    position_m: Array      # (3,) body frame
    axis: Array            # (3,) unit vector, body frame
    curve: str
    esc_index: int
    direction: int         # +1 / −1 between command and ESC
    esc_node_id: int | None = None   # the DroneCAN node of its ESC (None: learned from the first esc.Status)


@dataclass(frozen=True, eq=False)
class ThrustCurveTable:
    command: Array         # strictly increasing, −1 .. 1
    force_N: Array         # monotone non-decreasing, contains 0


@dataclass(frozen=True, eq=False)
class GainSet:
    k_D: Array
    k_I: Array
    Lambda: Array


@dataclass(frozen=True, eq=False)
class VehicleParams:
    """Everything a vehicle file says, validated; vectors per controlled DOF are in `dofs` order."""

    path: str
    name: str
    kind: str
    dofs: tuple[str, ...]
    dof_indices: tuple[int, ...]
    gravity_m_s2: float
    fluid_density_kg_m3: float
    mass_kg: float
    r_G_m: Array
    I_O: Array             # (3, 3) about the body origin
    M_A: Array             # (6, 6)
    D_L: Array             # (6, 6)
    D_quadratic: Array     # (6, 6, 6)
    D_cubic: Array         # (6, 6, 6)
    weight_N: float
    buoyancy_N: float
    r_B_m: Array
    thrusters: tuple[ThrusterParams, ...]
    thrust_curves: dict[str, ThrustCurveTable]
    wrench_box_max_abs: Array | None
    max_twist: Array
    priority_groups: tuple[tuple[int, ...], ...]
    wrench_weights: Array
    controller_default: str
    derivative_cutoff_hz: float
    anti_windup: str
    gains: dict[str, GainSet]
    ardusub_frame: str = "custom"     # ArduSub's FRAME_CONFIG name (ARDUSUB_FRAMES), for the ArduSub personality

    @property
    def M_RB(self) -> Array:
        return rigid_body_mass_matrix(self.mass_kg, self.r_G_m, self.I_O)

    def model(self) -> VehicleModel:
        """The kinetic model (eq. 1) these parameters describe."""
        return VehicleModel(
            name=self.name, dof_indices=self.dof_indices, M_RB_full=self.M_RB, M_A_full=self.M_A,
            D_L_full=self.D_L, D_quadratic_full=self.D_quadratic, D_cubic_full=self.D_cubic,
            weight_N=np.asarray(self.weight_N), buoyancy_N=np.asarray(self.buoyancy_N),
            r_G_m=self.r_G_m, r_B_m=self.r_B_m)


class _Table:
    """One TOML table being read: typed getters, and unknown keys reported at the end."""

    def __init__(self, path: str, prefix: str, data: Any) -> None:
        self.path, self.prefix = path, prefix
        if not isinstance(data, dict):
            self.fail("", "must be a table")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def key(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix and key else (self.prefix or key)

    def fail(self, key: str, message: str) -> NoReturn:
        raise VehicleFileError(f"{self.path}: {self.key(key)}: {message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ..., ) -> Any:
        if key not in self.data:
            if default is ...:
                self.fail(key, "is required")
            return default
        self.used.add(key)
        return self.data[key]

    @overload
    def table(self, key: str, required: Literal[True] = True) -> _Table: ...
    @overload
    def table(self, key: str, required: bool) -> _Table | None: ...

    def table(self, key: str, required: bool = True) -> _Table | None:
        if key not in self.data and not required:
            return None
        return _Table(self.path, self.key(key), self.raw(key))

    def string(self, key: str, choices: tuple[str, ...] | None = None, default: Any = ...) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str) or not value:
            self.fail(key, f"must be a non-empty string, got {value!r}")
        if choices is not None and value not in choices:
            self.fail(key, f"must be one of {', '.join(choices)}, got {value!r}")
        return value

    def number(self, key: str, default: Any = ..., positive: bool = False, non_negative: bool = False) -> float:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(key, f"must be finite, got {value}")
        if positive and value <= 0:
            self.fail(key, f"must be positive, got {value}")
        if non_negative and value < 0:
            self.fail(key, f"must not be negative, got {value}")
        return value

    def vector(self, key: str, length: int | None, default: Any = ..., positive: bool = False,
               non_negative: bool = False) -> Array:
        value = self.raw(key, default)
        if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, int | float) for v in value):
            self.fail(key, f"must be a list of numbers, got {value!r}")
        if length is not None and len(value) != length:
            self.fail(key, f"must have {length} entries, got {len(value)}")
        out = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(out)):
            self.fail(key, "must contain only finite numbers")
        if positive and np.any(out <= 0):
            self.fail(key, "must contain only positive numbers")
        if non_negative and np.any(out < 0):
            self.fail(key, "must not contain negative numbers")
        return out

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            self.fail(unknown[0], "is not a known key" + (f" (also unknown: {', '.join(unknown[1:])})"
                                                           if len(unknown) > 1 else ""))


def _matrix_entries(table: _Table, letter: str, suffix: bool) -> dict[tuple[int, int, int], float]:
    """Keys like a26 (suffix False) or d23_v (suffix True) -> {(i, j, k): value}, 0-based."""
    out: dict[tuple[int, int, int], float] = {}
    for key in list(table.data):
        ok = len(key) >= 3 and key[0] == letter and key[1] in "123456" and key[2] in "123456"
        k = -1
        if suffix:
            ok = ok and len(key) == 5 and key[3] == "_" and key[4] in DOF_NAMES
            k = DOF_NAMES.index(key[4]) if ok else -1
        else:
            ok = ok and len(key) == 3
        if not ok:
            form = f"{letter}ij_k (i, j in 1..6, k one of {' '.join(DOF_NAMES)})" if suffix else f"{letter}ij"
            table.fail(key, f"is not a known key; entries are named {form}")
        out[(int(key[1]) - 1, int(key[2]) - 1, k)] = table.number(key)
    return out


def load_vehicle(path: str | Path, overrides: Mapping[str, Any] | None = None) -> VehicleParams:
    """Read and validate a vehicle file, with optional overrides ``{"restoring.buoyancy_N": 120.17}``
    applied first (dotted keys into the file's tables). Raises VehicleFileError (file and key named)."""
    path_s = str(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise VehicleFileError(f"{path_s}: no such vehicle file") from None
    except OSError as exc:
        raise VehicleFileError(f"{path_s}: cannot be read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise VehicleFileError(f"{path_s}: is not valid TOML ({exc})") from None
    for dotted, value in (overrides or {}).items():
        apply_override(data, dotted, value, path_s)
    return parse_vehicle(data, path_s)


def apply_override(data: dict[str, Any], dotted: str, value: Any, path: str = "<vehicle>") -> None:
    """Set ``data[a][b]... = value`` for dotted key "a.b...", creating no tables that do not exist."""
    *tables, leaf = dotted.split(".")
    node: Any = data
    for i, part in enumerate(tables):
        if not isinstance(node, dict) or part not in node or not isinstance(node[part], dict):
            raise VehicleFileError(f"{path}: {'.'.join(tables[: i + 1])}: override names no table of the file")
        node = node[part]
    if not leaf:
        raise VehicleFileError(f"{path}: {dotted!r}: an override needs a key")
    node[leaf] = value


def parse_override(text: str) -> tuple[str, Any]:
    """"KEY=VALUE" with VALUE in TOML syntax (``restoring.r_B_m=[0,0,0]``) -> (key, value)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise VehicleFileError(f"override {text!r} must look like KEY=VALUE (VALUE in TOML syntax)")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        raise VehicleFileError(f"override {text!r}: {raw.strip()!r} is not a TOML value") from None
    return key.strip(), value


def parse_vehicle(data: dict[str, Any], path: str = "<vehicle>") -> VehicleParams:
    """Validate an already parsed vehicle mapping (see `load_vehicle`)."""
    root = _Table(path, "", data)

    vehicle = root.table("vehicle")
    name = vehicle.string("name")
    kind = vehicle.string("kind", VEHICLE_KINDS)
    ardusub_frame = vehicle.string("ardusub_frame", ARDUSUB_FRAMES, default="custom")
    dofs_raw = vehicle.raw("dofs")
    if (not isinstance(dofs_raw, list) or not dofs_raw or any(d not in DOF_NAMES for d in dofs_raw)
            or len(set(dofs_raw)) != len(dofs_raw)
            or [DOF_NAMES.index(d) for d in dofs_raw] != sorted(DOF_NAMES.index(d) for d in dofs_raw)):
        vehicle.fail("dofs", f"must list distinct DOFs from {' '.join(DOF_NAMES)} in that order, got {dofs_raw!r}")
    dofs = tuple(dofs_raw)
    dof_indices = tuple(DOF_NAMES.index(d) for d in dofs)
    n = len(dofs)
    vehicle.finish()

    env = root.table("environment")
    gravity = env.number("gravity_m_s2", positive=True)
    density = env.number("fluid_density_kg_m3", positive=True)
    env.finish()

    rb = root.table("rigid_body")
    mass = rb.number("mass_kg", positive=True)
    r_G = rb.vector("r_G_m", 3)
    moments = [rb.number(k, positive=True) for k in ("Ix_kg_m2", "Iy_kg_m2", "Iz_kg_m2")]
    products = [rb.number(k, default=0.0) for k in ("Ixy_kg_m2", "Ixz_kg_m2", "Iyz_kg_m2")]
    about = rb.string("inertia_about", ("origin", "cg"), default="origin")
    I_given = inertia_tensor(*moments, *products)  # about the point `inertia_about` names
    I_O = I_given if about == "origin" else inertia_about_origin(I_given, mass, r_G)
    rb.finish()

    am = root.table("added_mass")
    scale = am.number("scale", default=1.0, positive=True)
    M_A = np.zeros((6, 6))
    entries = {k: v for k, v in am.data.items() if k != "scale"}
    am_entries = _Table(path, "added_mass", entries)
    for (i, j, _), value in _matrix_entries(am_entries, "a", suffix=False).items():
        if i > j:
            am.fail(f"a{i + 1}{j + 1}", f"give the symmetric entry as a{j + 1}{i + 1} (i <= j)")
        M_A[i, j] = M_A[j, i] = scale * value
    am.used |= set(entries)
    am.finish()

    D_L, Q, K = np.zeros((6, 6)), np.zeros((6, 6, 6)), np.zeros((6, 6, 6))
    damping = root.table("damping", required=False)
    if damping is not None:
        for sub, target in (("linear", None), ("quadratic", Q), ("cubic", K)):
            t = damping.table(sub, required=False)
            if t is None:
                continue
            for (i, j, k), value in _matrix_entries(t, "d", suffix=target is not None).items():
                if target is None:
                    D_L[i, j] = value
                else:
                    target[k, i, j] = value
            t.used |= set(t.data)
            t.finish()
        damping.finish()
    # D_L need not be dissipative on its own (CyberShip II's published Y_r, N_v are not): the paper's
    # proof only needs k_D* = Φ⁻ᵀDΦ⁻¹ + k_D > 0, which the controller assembly checks against the gains.
    sel = np.asarray(dof_indices)

    rest = root.table("restoring")
    weight = rest.number("weight_N", non_negative=True)
    buoyancy = rest.number("buoyancy_N", non_negative=True)
    r_B = rest.vector("r_B_m", 3)
    rest.finish()

    M_RB = rigid_body_mass_matrix(mass, r_G, I_O)
    if np.linalg.eigvalsh(M_RB).min() <= 0:
        root.fail("rigid_body", "describes no physical body: its mass matrix M_RB is not positive definite "
                  "(the inertia about the CG, I_O + m S(r_G)², must be positive definite; check the signs of "
                  "the products of inertia and inertia_about)")
    M = M_RB + M_A
    M_r = M[np.ix_(sel, sel)]
    if np.linalg.eigvalsh(M_r).min() <= 0:
        root.fail("added_mass", "with rigid_body gives a mass matrix M that is not positive definite over "
                  f"the DOFs {' '.join(dofs)}")

    curves: dict[str, ThrustCurveTable] = {}
    ct = root.table("thrust_curves", required=False)
    if ct is not None:
        for curve_name in list(ct.data):
            t = ct.table(curve_name)
            command = t.vector("command", None)
            force = t.vector("force_N", len(command))
            if len(command) < 2 or np.any(np.diff(command) <= 0) or command[0] != -1.0 or command[-1] != 1.0:
                t.fail("command", "must be strictly increasing from -1 to 1 with at least 2 points")
            if np.any(np.diff(force) < 0):
                t.fail("force_N", "must be non-decreasing (a thrust curve is monotone)")
            if not (force[0] <= 0.0 <= force[-1]):
                t.fail("force_N", "must contain zero thrust")
            t.finish()
            curves[curve_name] = ThrustCurveTable(command, force)
        ct.finish()

    thrusters: list[ThrusterParams] = []
    raw_thrusters = root.raw("thrusters", default=[])
    if not isinstance(raw_thrusters, list):
        root.fail("thrusters", "must be an array of tables ([[thrusters]])")
    seen_esc: set[int] = set()
    seen_node: set[int] = set()
    for idx, raw in enumerate(raw_thrusters):
        t = _Table(path, f"thrusters[{idx}]", raw)
        axis = t.vector("axis", 3)
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            t.fail("axis", "must not be the zero vector")
        curve = t.string("curve")
        if curve not in curves:
            t.fail("curve", f"names no [thrust_curves.{curve}] table")
        esc = t.raw("esc_index")
        if isinstance(esc, bool) or not isinstance(esc, int) or not 0 <= esc < 20:
            t.fail("esc_index", f"must be an integer 0..19, got {esc!r}")
        if esc in seen_esc:
            t.fail("esc_index", f"{esc} is used by two thrusters")
        seen_esc.add(esc)
        direction = t.raw("direction", default=1)
        if direction not in (1, -1) or isinstance(direction, bool):
            t.fail("direction", f"must be 1 or -1, got {direction!r}")
        node = t.raw("esc_node_id", default=None)
        if node is not None:
            if isinstance(node, bool) or not isinstance(node, int) or not 1 <= node <= 127:
                t.fail("esc_node_id", f"must be a DroneCAN node id, an integer 1..127, got {node!r}")
            if node in seen_node:
                t.fail("esc_node_id", f"{node} is the ESC of two thrusters")
            seen_node.add(node)
        thrusters.append(ThrusterParams(t.string("name"), t.vector("position_m", 3), axis / norm, curve,
                                        esc, int(direction), node))
        t.finish()

    box = root.table("wrench_box", required=False)
    box_max = None
    if box is not None:
        box_max = box.vector("max_abs", n, positive=True)
        box.finish()
    if (box_max is None) == (not thrusters):
        root.fail("thrusters", "exactly one of [[thrusters]] or [wrench_box] must describe the actuation")

    lim = root.table("limits")
    max_twist = lim.vector("max_twist", n, positive=True)
    lim.finish()

    groups: tuple[tuple[int, ...], ...] = (tuple(range(n)),)
    weights = np.ones(n)
    alloc = root.table("allocation", required=False)
    if alloc is not None:
        raw_groups = alloc.raw("priority_groups", default=[list(dofs)])
        flat = [d for g in raw_groups for d in g] if isinstance(raw_groups, list) and all(
            isinstance(g, list) for g in raw_groups) else None
        if flat is None or sorted(flat) != sorted(dofs) or len(flat) != n:
            alloc.fail("priority_groups", f"must partition the DOFs {' '.join(dofs)} into lists, got {raw_groups!r}")
        groups = tuple(tuple(dofs.index(d) for d in g) for g in raw_groups if g)
        weights = alloc.vector("wrench_weights", n, default=[1.0] * n, positive=True)
        alloc.finish()

    ctl = root.table("controller")
    default = ctl.string("default", CONTROLLER_KINDS)
    cutoff = ctl.number("setpoint_derivative_cutoff_hz", default=5.0, positive=True)
    anti_windup = ctl.string("anti_windup", ANTI_WINDUP_MODES, default="conditional")
    gains: dict[str, GainSet] = {}
    for kind_name in CONTROLLER_KINDS:
        g = ctl.table(kind_name, required=kind_name == default)
        if g is None:
            continue
        gains[kind_name] = GainSet(g.vector("k_D", n, positive=True), g.vector("k_I", n, positive=True),
                                   g.vector("Lambda", n, positive=True))
        g.finish()
    ctl.finish()
    root.finish()

    return VehicleParams(
        path=path, name=name, kind=kind, dofs=dofs, dof_indices=dof_indices, gravity_m_s2=gravity,
        fluid_density_kg_m3=density, mass_kg=mass, r_G_m=r_G, I_O=I_O, M_A=M_A, D_L=D_L, D_quadratic=Q,
        D_cubic=K, weight_N=weight, buoyancy_N=buoyancy, r_B_m=r_B, thrusters=tuple(thrusters),
        thrust_curves=curves, wrench_box_max_abs=box_max, max_twist=max_twist, priority_groups=groups,
        wrench_weights=weights, controller_default=default, derivative_cutoff_hz=cutoff,
        anti_windup=anti_windup, gains=gains, ardusub_frame=ardusub_frame)


def move_origin(params: VehicleParams, point_m: Array) -> VehicleParams:
    """The same vehicle described about another body origin, ``point_m`` (old body frame), e.g. r_G.

    ν at the new origin relates to the old by ν_old = H ν_new with H = [[I, S(point)], [0, I]] (the
    old origin sits at −point from the new one), so M_new = Hᵀ M_old H (Fossen eq. 3.42 in reverse);
    r_G and r_B shift by −point; D is transformed the same way. Gains, limits and thrusters are kept in
    their numbers: they are read about the new origin (for thrusters the positions are shifted)."""
    from dataclasses import replace

    from gcs_bridge.model.kinematics import skew

    point = np.asarray(point_m, dtype=float)
    H = np.eye(6)
    H[:3, 3:] = skew(point)
    r_G_new = params.r_G_m - point
    # inertia about the CG, then about the new origin (parallel axis twice)
    I_G = params.I_O + params.mass_kg * (skew(params.r_G_m) @ skew(params.r_G_m))
    I_new = I_G - params.mass_kg * (skew(r_G_new) @ skew(r_G_new))

    def tr(A: Array) -> Array:
        return H.T @ A @ H
    thrusters = tuple(replace(t, position_m=t.position_m - point) for t in params.thrusters)
    return replace(params, r_G_m=r_G_new, I_O=I_new, M_A=tr(params.M_A), D_L=tr(params.D_L),
                   D_quadratic=np.array([tr(q) for q in params.D_quadratic]),
                   D_cubic=np.array([tr(k) for k in params.D_cubic]), r_B_m=params.r_B_m - point,
                   thrusters=thrusters)
