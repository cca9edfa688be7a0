"""Scenario files: the TOML contract of ``../shared/SCENARIOS.md``, validated before any work.

``load_scenario(path, overrides)`` parses the file, applies ``--set KEY=VALUE`` overrides,
validates the schema (unknown keys, types, units, ranges) and the cross-references (component
and interface names, a single tree of hinges, sensor points inside the mesh, free axes for
gimbal loads...). Every refusal is a :class:`ScenarioError` whose message names the file, the
key path and the reason. The result is an immutable :class:`Scenario` (frozen pydantic models).
"""
from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .gimbal import SEQUENCES

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Quat = Annotated[list[float], Field(min_length=4, max_length=4)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]
Bool3 = Annotated[list[bool], Field(min_length=3, max_length=3)]
FACES = ("x-", "x+", "y-", "y+", "z-", "z+")


class ScenarioError(ValueError):
    """A scenario file or override that breaks the contract: ``file: key.path: reason``."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _unit_quat(q: list[float]) -> list[float]:
    n = float(np.linalg.norm(q))
    if not 0.999 < n < 1.001:
        raise ValueError(f"quaternion [w, x, y, z] must have unit norm (got norm {n:.6g})")
    return [float(x) / n for x in q]


class Material(_Model):
    E: float = Field(gt=0, description="Young's modulus, Pa")
    nu: float = Field(gt=-1.0, lt=0.5, description="Poisson ratio")
    rho: float = Field(gt=0, description="density, kg/m^3")


class Patch(_Model):
    """An interface or sensor location: a face of the box, or a point (with optional radius)."""
    face: Literal["x-", "x+", "y-", "y+", "z-", "z+"] | None = None
    point: Vec3 | None = None
    radius: float | None = Field(default=None, gt=0, description="m; nodes within radius of the point")

    @model_validator(mode="after")
    def _one_of(self):
        if (self.face is None) == (self.point is None):
            raise ValueError("give exactly one of 'face' or 'point'")
        if self.radius is not None and self.point is None:
            raise ValueError("'radius' goes with 'point'")
        return self


class _Component(_Model):
    """What every component kind shares: at least one interface."""

    @field_validator("interfaces", check_fields=False)
    @classmethod
    def _some_interface(cls, v):
        if not v:
            raise ValueError("a component needs at least one interface")
        return v


class BoxComponent(_Component):
    """A flexible component: structured solid mesh of a box."""
    shape: Literal["box"]
    size: Vec3
    corner: Vec3 = [0.0, 0.0, 0.0]
    divisions: Annotated[list[int], Field(min_length=3, max_length=3)]
    element: Literal["hex27", "hex8i", "hex8"] = "hex27"
    material: str
    fixed_interface_modes: int = Field(ge=0)
    interfaces: dict[str, Patch]
    sensors: dict[str, Patch] = {}

    @field_validator("size")
    @classmethod
    def _pos_size(cls, v):
        if min(v) <= 0:
            raise ValueError("box edge lengths must be positive")
        return v

    @field_validator("divisions")
    @classmethod
    def _pos_div(cls, v):
        if min(v) < 1:
            raise ValueError("divisions must be at least 1 along every axis")
        return v



class RigidComponent(_Component):
    """A rigid component: mass properties only."""
    shape: Literal["rigid"]
    mass: float = Field(gt=0, description="kg")
    com: Vec3 = [0.0, 0.0, 0.0]
    inertia: Mat3
    interfaces: dict[str, Patch]
    sensors: dict[str, Patch] = {}

    @field_validator("inertia")
    @classmethod
    def _spd(cls, v):
        J = np.array(v, dtype=float)
        if not np.allclose(J, J.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(J).max())):
            raise ValueError("inertia must be symmetric")
        ev = np.linalg.eigvalsh(J)
        if ev.min() <= 0:
            raise ValueError(f"inertia must be positive definite (eigenvalues {ev.tolist()})")
        if ev.max() > ev.sum() - ev.max() + 1e-9 * ev.max():
            raise ValueError(f"inertia violates the triangle inequality (principal moments {ev.tolist()})")
        return v

    @field_validator("interfaces", "sensors")
    @classmethod
    def _points_only(cls, v):
        for k, p in v.items():
            if p.point is None:
                raise ValueError(f"{k}: a rigid component's interfaces and sensors are points")
        return v



ComponentSpec = Annotated[Union[BoxComponent, RigidComponent], Field(discriminator="shape")]


class Body(_Model):
    name: str
    component: str
    position: Vec3 | None = None
    orientation: Quat | None = None
    velocity: Vec3 | None = None
    angular_velocity: Vec3 | None = None

    @field_validator("orientation")
    @classmethod
    def _q(cls, v):
        return None if v is None else _unit_quat(v)


class Hinge(_Model):
    name: str
    inboard: str
    outboard: str
    sequence: str = "123"
    p_triad: Quat = [1.0, 0.0, 0.0, 0.0]
    q_triad: Quat = [1.0, 0.0, 0.0, 0.0]
    free: Bool3 = [False, False, False]
    angles: Vec3 = [0.0, 0.0, 0.0]
    rates: Vec3 = [0.0, 0.0, 0.0]
    stiffness: Vec3 = [0.0, 0.0, 0.0]
    damping: Vec3 = [0.0, 0.0, 0.0]

    @field_validator("sequence")
    @classmethod
    def _seq(cls, v):
        if v not in SEQUENCES:
            raise ValueError(f"unknown Euler sequence {v!r}; expected one of {', '.join(SEQUENCES)}")
        return v

    @field_validator("p_triad", "q_triad")
    @classmethod
    def _q(cls, v):
        return _unit_quat(v)

    @field_validator("inboard", "outboard")
    @classmethod
    def _dotted(cls, v):
        if v.count(".") != 1 or not all(v.split(".")):
            raise ValueError(f"{v!r}: expected 'body.interface'")
        return v

    @field_validator("stiffness", "damping")
    @classmethod
    def _nonneg(cls, v):
        if min(v) < 0:
            raise ValueError("must be non-negative")
        return v


class Profile(_Model):
    kind: Literal["step", "pulse", "bang_bang", "versine_bang_bang", "table"]
    peak: float = 0.0
    start: float = 0.0
    duration: float | None = Field(default=None, gt=0)
    times: list[float] | None = None
    values: list[float] | None = None

    @model_validator(mode="after")
    def _complete(self):
        if self.kind == "table":
            if self.times is None or self.values is None:
                raise ValueError("a 'table' profile needs 'times' and 'values'")
            if len(self.times) != len(self.values) or len(self.times) < 2:
                raise ValueError("'times' and 'values' need the same length, at least 2")
            if np.any(np.diff(self.times) <= 0):
                raise ValueError("'times' must increase strictly")
        elif self.kind in ("pulse", "bang_bang", "versine_bang_bang") and self.duration is None:
            raise ValueError(f"a {self.kind!r} profile needs 'duration'")
        return self


class Load(_Model):
    name: str | None = None
    kind: Literal["gimbal_torque", "body_torque", "body_force"]
    hinge: str | None = None
    axis: int | None = Field(default=None, ge=1, le=3)
    body: str | None = None
    sensor: str | None = None
    vector: Vec3 | None = None
    profile: Profile

    @model_validator(mode="after")
    def _fields(self):
        if self.kind == "gimbal_torque":
            if self.hinge is None or self.axis is None:
                raise ValueError("a gimbal_torque needs 'hinge' and 'axis'")
        else:
            if self.body is None or self.sensor is None or self.vector is None:
                raise ValueError(f"a {self.kind} needs 'body', 'sensor' (its point of application) and 'vector'")
        return self


class Command(_Model):
    """Command of a gimbal controller (angle relative to the hinge's initial angle).
    ``slew``: cycloidal rest-to-rest move by ``angle`` over ``duration`` from ``start``;
    ``hold``: constant ``angle``; ``spin_up``: the Kane-Ryan-Banerjee spin-up to ``rate`` (rad/s)
    over ``duration`` T from ``start``: (W/T)[t^2/2 + (T/2 pi)^2 (cos(2 pi t/T) - 1)] for t < T,
    then W (t - T/2)."""
    kind: Literal["slew", "hold", "spin_up"] = "slew"
    angle: float = 0.0
    rate: float = 0.0
    start: float = 0.0
    duration: float = Field(default=1.0, gt=0)


class Controller(_Model):
    name: str | None = None
    kind: Literal["gimbal_pd", "attitude_pd", "inverse_inertia"]
    hinge: str | None = None
    axis: int | None = Field(default=None, ge=1, le=3)
    kp: float = Field(default=0.0, ge=0)
    kd: float = Field(default=0.0, ge=0)
    command: Command = Command(kind="hold")
    attitude: Quat = [1.0, 0.0, 0.0, 0.0]
    sampled: bool = True      # gimbal_pd: false = an analog servo (continuous PD, see README)

    @model_validator(mode="after")
    def _fields(self):
        if self.kind in ("gimbal_pd", "inverse_inertia") and (self.hinge is None or self.axis is None):
            raise ValueError(f"a {self.kind} controller needs 'hinge' and 'axis'")
        return self


class Outputs(_Model):
    channels: list[str] = []


class Solver(_Model):
    duration: float = Field(default=10.0, gt=0)
    step: float = Field(default=0.01, gt=0, description="output and control sample period, s")
    cutoff_hz: float = Field(default=30.0, ge=0)
    retained_modes: int | None = Field(default=None, ge=0, description="override cutoff_hz by a count")
    residual: bool = True
    modal_damping: float = Field(default=0.0, ge=0, lt=1)
    update_threshold_deg: float = Field(default=5.0, gt=0)
    mode_updates: bool = True
    rigid_substeps: int = Field(default=1, ge=1)
    flexible: bool = Field(default=True, description="false: the rigid tree alone, no FB (an ablation)")


class Reference(_Model):
    step: float | Literal["auto"] = 1e-4
    tolerance: float = Field(default=1e-3, gt=0)
    min_step: float = Field(default=1e-5, gt=0)

    @field_validator("step")
    @classmethod
    def _pos(cls, v):
        if v != "auto" and v <= 0:
            raise ValueError("step must be positive or \"auto\"")
        return v


class Variant(_Model):
    """A named set of ``--set`` overrides shipped with the file (e.g. ``ci``: the CI size)."""
    description: str = ""
    overrides: list[str] = []


class Scenario(_Model):
    name: str
    description: str = ""
    materials: dict[str, Material] = {}
    components: dict[str, ComponentSpec]
    bodies: list[Body] = Field(min_length=1)
    hinges: list[Hinge] = []
    loads: list[Load] = []
    controllers: list[Controller] = []
    outputs: Outputs = Outputs()
    solver: Solver = Solver()
    reference: Reference = Reference()
    variants: dict[str, Variant] = {}

    # -- lookups -------------------------------------------------------------------------------
    def body(self, name: str) -> Body:
        return next(b for b in self.bodies if b.name == name)

    def body_index(self, name: str) -> int:
        return next(i for i, b in enumerate(self.bodies) if b.name == name)

    def hinge(self, name: str) -> Hinge:
        return next(h for h in self.hinges if h.name == name)

    def component_of(self, body: str):
        return self.components[self.body(body).component]


# ---------------------------------------------------------------------------------------------
# loading, overrides and cross-reference checks
# ---------------------------------------------------------------------------------------------

def _fmt_loc(loc) -> str:
    return ".".join(str(x) for x in loc if not (isinstance(x, str) and x in ("box", "rigid")))


def _list_index(lst: list, key: str, path: str) -> int:
    if key.lstrip("-").isdigit():
        i = int(key)
        if not -len(lst) <= i < len(lst):
            raise KeyError(f"{path}: index {i} out of range (length {len(lst)})")
        return i
    for i, item in enumerate(lst):
        if isinstance(item, dict) and item.get("name") == key:
            return i
    names = [item.get("name") for item in lst if isinstance(item, dict)]
    raise KeyError(f"{path}: no entry named {key!r} (names: {names})")


def apply_override(raw: dict, assignment: str) -> None:
    """Apply one ``KEY=VALUE`` override in place; VALUE is a TOML value."""
    if "=" not in assignment:
        raise ScenarioError(f"--set {assignment!r}: expected KEY=VALUE")
    key, text = assignment.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"--set {key}: value {text!r} is not a TOML value ({e})") from None
    parts = key.split(".")
    node = raw
    try:
        for depth, part in enumerate(parts[:-1]):
            path = ".".join(parts[: depth + 1])
            if isinstance(node, list):
                node = node[_list_index(node, part, path)]
            else:
                if part not in node:
                    node[part] = {}
                node = node[part]
        last = parts[-1]
        if isinstance(node, list):
            node[_list_index(node, last, key)] = value
        else:
            node[last] = value
    except KeyError as e:
        raise ScenarioError(f"--set {key}: {e.args[0]}") from None


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = (),
                  variant: str | None = None) -> Scenario:
    """Read, apply a shipped variant's overrides (``[variants.NAME]``), then ``overrides``, and
    validate. Raises :class:`ScenarioError` naming file, key and reason."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    if variant is not None:
        vs = raw.get("variants", {})
        if variant not in vs:
            raise ScenarioError(f"{path}: variants.{variant}: no such variant (defined: {sorted(vs)})")
        overrides = list(vs[variant].get("overrides", [])) + list(overrides)
    for a in overrides:
        try:
            apply_override(raw, a)
        except ScenarioError as e:
            raise ScenarioError(f"{path}: {e}") from None
    return parse_scenario(raw, source=str(path))


def parse_scenario(raw: dict, source: str = "<scenario>") -> Scenario:
    try:
        sc = Scenario.model_validate(raw)
    except ValidationError as e:
        msgs = []
        for err in e.errors():
            loc = _fmt_loc(err["loc"])
            msg = err["msg"]
            if err["type"] == "extra_forbidden":
                msg = "unknown key"
            msgs.append(f"{source}: {loc}: {msg}")
        raise ScenarioError("\n".join(msgs)) from None
    problems = check_references(sc)
    if problems:
        raise ScenarioError("\n".join(f"{source}: {p}" for p in problems))
    return sc


def _unique(names, where):
    seen, out = set(), []
    for i, n in enumerate(names):
        if n is None:
            continue
        if n in seen:
            out.append(f"{where}.{i}.name: duplicate name {n!r}")
        seen.add(n)
    return out


def _patch_in_box(comp: BoxComponent, patch: Patch, where: str) -> list[str]:
    if patch.point is None:
        return []
    lo = np.array(comp.corner)
    hi = lo + np.array(comp.size)
    tol = 1e-9 * float(np.max(comp.size))
    p = np.array(patch.point)
    if np.any(p < lo - tol) or np.any(p > hi + tol):
        return [f"{where}.point: {patch.point} lies outside the component's bounding box "
                f"{lo.tolist()} .. {hi.tolist()}"]
    return []


def check_references(sc: Scenario) -> list[str]:
    """Cross-reference and topology checks; returns messages ``key.path: reason``."""
    out: list[str] = []
    for cname, c in sc.components.items():
        if isinstance(c, BoxComponent):
            if c.material not in sc.materials:
                out.append(f"components.{cname}.material: unknown material {c.material!r} "
                           f"(defined: {sorted(sc.materials)})")
            for kind in ("interfaces", "sensors"):
                for pname, p in getattr(c, kind).items():
                    out += _patch_in_box(c, p, f"components.{cname}.{kind}.{pname}")
    out += _unique([b.name for b in sc.bodies], "bodies")
    out += _unique([h.name for h in sc.hinges], "hinges")
    out += _unique([ld.name for ld in sc.loads], "loads")
    out += _unique([c.name for c in sc.controllers], "controllers")
    body_names = {b.name for b in sc.bodies}
    for i, b in enumerate(sc.bodies):
        if b.component not in sc.components:
            out.append(f"bodies.{i}.component: unknown component {b.component!r} "
                       f"(defined: {sorted(sc.components)})")
        if i > 0 and (b.position is not None or b.orientation is not None or b.velocity is not None
                      or b.angular_velocity is not None):
            out.append(f"bodies.{i}: only the root body (the first) takes position/orientation/"
                       f"velocity/angular_velocity; body {b.name!r} is placed by its hinge")
    if out:
        return out

    # hinges: references, then the tree
    parent_of: dict[str, str] = {}
    used_ifaces: dict[str, str] = {}
    for i, h in enumerate(sc.hinges):
        for side in ("inboard", "outboard"):
            bname, iname = getattr(h, side).split(".")
            if bname not in body_names:
                out.append(f"hinges.{i}.{side}: unknown body {bname!r} in {getattr(h, side)!r}")
                continue
            comp = sc.component_of(bname)
            if iname not in comp.interfaces:
                out.append(f"hinges.{i}.{side}: body {bname!r} (component {sc.body(bname).component!r}) "
                           f"has no interface {iname!r} (interfaces: {sorted(comp.interfaces)})")
            full = f"{bname}.{iname}"
            if full in used_ifaces:
                out.append(f"hinges.{i}.{side}: interface {full!r} is already used by hinge "
                           f"{used_ifaces[full]!r}")
            used_ifaces[full] = h.name
        pb, qb = h.inboard.split(".")[0], h.outboard.split(".")[0]
        if pb == qb:
            out.append(f"hinges.{i}: inboard and outboard are the same body {pb!r}")
        if qb in parent_of:
            out.append(f"hinges.{i}.outboard: body {qb!r} already hangs from another hinge "
                       f"(a body has one inboard hinge in a tree)")
        parent_of[qb] = pb
    if out:
        return out
    root = sc.bodies[0].name
    if root in parent_of:
        out.append(f"hinges: the root body {root!r} (first in [[bodies]]) cannot be outboard of a hinge")
    for i, b in enumerate(sc.bodies[1:], start=1):
        if b.name not in parent_of:
            out.append(f"bodies.{i}: body {b.name!r} is not outboard of any hinge: two roots "
                       f"({root!r} and {b.name!r}); every body but the first hangs from one hinge")
    for b in body_names:  # cycles
        seen, cur = set(), b
        while cur in parent_of:
            if cur in seen:
                out.append(f"hinges: the hinges form a cycle through body {b!r}")
                break
            seen.add(cur)
            cur = parent_of[cur]
        if out and "cycle" in out[-1]:
            break

    # loads and controllers
    hinge_names = {h.name: h for h in sc.hinges}

    def _free_axis(where, hname, axis):
        if hname not in hinge_names:
            return [f"{where}.hinge: unknown hinge {hname!r} (hinges: {sorted(hinge_names)})"]
        if not hinge_names[hname].free[axis - 1]:
            return [f"{where}.axis: axis {axis} of hinge {hname!r} is locked; gimbal loads and "
                    f"controllers act on free axes (free = {hinge_names[hname].free})"]
        return []

    for i, ld in enumerate(sc.loads):
        if ld.kind == "gimbal_torque":
            out += _free_axis(f"loads.{i}", ld.hinge, ld.axis)
        else:
            if ld.body not in body_names:
                out.append(f"loads.{i}.body: unknown body {ld.body!r}")
            elif ld.sensor not in sc.component_of(ld.body).sensors:
                out.append(f"loads.{i}.sensor: body {ld.body!r} has no sensor {ld.sensor!r} "
                           f"(sensors: {sorted(sc.component_of(ld.body).sensors)})")
    for i, c in enumerate(sc.controllers):
        if c.kind in ("gimbal_pd", "inverse_inertia"):
            out += _free_axis(f"controllers.{i}", c.hinge, c.axis)

    # outputs
    for i, ch in enumerate(sc.outputs.channels):
        err = channel_problem(sc, ch)
        if err:
            out.append(f"outputs.channels.{i}: {ch!r}: {err}")

    # gimbal lock at the initial configuration
    from .gimbal import check_regular
    for i, h in enumerate(sc.hinges):
        try:
            check_regular(h.name, h.sequence, h.angles, h.free)
        except ValueError as e:
            out.append(f"hinges.{i}.angles: {e}")
    return out


CHANNEL_KINDS = {"hinge": ("angle", "rigid", "rate"), "sensor": ("disp", "pos", "rot"),
                 "body": ("attitude", "rate")}


def channel_problem(sc: Scenario, ch: str) -> str | None:
    """None if channel ``ch`` is valid for ``sc``, else the reason."""
    parts = ch.split(".")
    if parts[0] == "hinge" and len(parts) == 3:
        h, q = parts[1], parts[2]
        if h not in {x.name for x in sc.hinges}:
            return f"unknown hinge {h!r}"
        for kind in CHANNEL_KINDS["hinge"]:
            if q.startswith(kind) and q[len(kind):] in ("1", "2", "3"):
                return None
        return "expected hinge.<h>.angle<k>, rigid<k> or rate<k> with k in 1..3"
    if parts[0] == "sensor" and len(parts) == 4:
        b, s, q = parts[1:]
        if b not in {x.name for x in sc.bodies}:
            return f"unknown body {b!r}"
        if s not in sc.component_of(b).sensors:
            return f"body {b!r} has no sensor {s!r}"
        if q not in CHANNEL_KINDS["sensor"]:
            return "expected sensor.<b>.<s>.disp, pos or rot"
        return None
    if parts[0] == "body" and len(parts) == 3:
        b, q = parts[1:]
        if b not in {x.name for x in sc.bodies}:
            return f"unknown body {b!r}"
        if q not in CHANNEL_KINDS["body"]:
            return "expected body.<b>.attitude or rate"
        return None
    return "unknown channel form (see the channel table: hinge.<h>.angle<k>, sensor.<b>.<s>.rot, ...)"


def channel_columns(ch: str) -> list[str]:
    """Column names of one channel in the output table."""
    q = ch.split(".")[-1]
    if ch.startswith("hinge."):
        return [ch]
    if q == "attitude":
        return [f"{ch}.{c}" for c in "wxyz"]
    return [f"{ch}.{c}" for c in "xyz"]
