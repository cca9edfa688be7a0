"""Scenario files: the TOML contract of ``../shared/SCENARIOS.md``, validated before any work.

``load_scenario(path, overrides)`` reads the file, applies ``--set KEY=VALUE`` overrides,
validates the schema (unknown keys, types, units, ranges) and the cross-references (component
and interface names, a single tree of hinges, sensor points inside the mesh, free axes for
gimbal loads...). Every refusal is a :class:`ScenarioError` whose message names the file, the
key path and the reason. The result is an immutable :class:`Scenario` (frozen pydantic models).
Validation builds no mesh and assembles no matrix: it is cheap (milliseconds) for any input.

What is refused, beyond names, ranges and references:

* Types are strict: a number is a TOML integer or float (``mass = 300`` is fine), never a
  boolean or a string (``step = true`` and ``step = "3"`` are refused); a boolean is ``true`` or
  ``false``, never a number; an integer key (``divisions``, ``axis``, ...) takes no float.
* Every number is finite: ``nan`` and ``inf`` are refused in every key.
* Time: ``solver.step`` not longer than ``solver.duration`` and the duration a whole number of
  steps (to 0.1 %: the samples are ``k * step`` up to ``round(duration / step)``, so the run
  would otherwise end early or late); a numeric ``reference.step`` not longer than
  ``solver.step`` (the reference takes at most one sample interval per step, so a longer one
  would silently run at ``solver.step``); ``reference.min_step`` not above a numeric
  ``reference.step``.
* Size limits, checked from the file before anything is allocated (machine: 24 GiB, 2 cores):
  :data:`MAX_NODES` nodes per box component (hex27: (2nx+1)(2ny+1)(2nz+1), hex8/hex8i:
  (nx+1)(ny+1)(nz+1)) and :data:`MAX_SAMPLES` output samples (``duration / step + 1``).
* ``fixed_interface_modes`` of a box above its interior degrees of freedom (3 x the nodes on no
  interface patch, counted on the node grid; files and overrides only: see
  :func:`parse_scenario`).
* Angles (hinge ``angles``, controller ``command.angle``) beyond 2 pi in magnitude: radians
  are expected, and such a value is almost surely in degrees (the message converts it).
* File-level problems: a missing, unreadable, empty, binary or non-UTF-8 file, a directory, a
  file above :data:`MAX_FILE_BYTES`, TOML nested too deeply for the parser, malformed
  ``[variants]``, ``--set`` overrides without ``=``, with a value that is not one TOML value, or
  that set a key inside a number or a string.
"""
from __future__ import annotations

import copy
import json
import math
import tomllib
from datetime import date, datetime, time
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (AllowInfNan, BaseModel, ConfigDict, Field, Strict, ValidationError, field_validator,
                      model_validator)

from .gimbal import SEQUENCES

#: A number: a TOML integer or float (ints are converted to float), finite; never a boolean or a
#: string.
Num = Annotated[float, Strict(), AllowInfNan(False)]
#: An integer: a TOML integer, never a float or a boolean.
Int = Annotated[int, Strict()]
#: A boolean: ``true`` / ``false``, never a number or a string.
Bool = Annotated[bool, Strict()]
Str = Annotated[str, Strict()]

Vec3 = Annotated[list[Num], Field(min_length=3, max_length=3)]
Quat = Annotated[list[Num], Field(min_length=4, max_length=4)]
Mat3 = Annotated[list[Vec3], Field(min_length=3, max_length=3)]
Bool3 = Annotated[list[Bool], Field(min_length=3, max_length=3)]
FACES = ("x-", "x+", "y-", "y+", "z-", "z+")

#: Largest box mesh accepted, in nodes per component. The Craig-Bampton reduction factorises
#: the interior stiffness with SuperLU; measured on this 24 GiB, 2-core machine (hex27 slab,
#: one face interface, 20 modes): 19,159 nodes 1.0 GB peak and 18 s, 54,225 nodes 3.7 GB and
#: 141 s; the memory grows like nodes^1.3, so 200,000 nodes is ~20 GB (and ~30 min), about what
#: fits. Blockier meshes fill in more.
MAX_NODES = 200_000
#: Largest number of output samples ``duration / step + 1``: the output table alone is
#: samples x (1 + channel components) x 8 bytes (2e7 samples x 20 columns: 3.4 GB), and the run
#: costs at least one rigid-body RK4 step per sample.
MAX_SAMPLES = 20_000_000
#: Largest scenario file read (real ones are a few kB).
MAX_FILE_BYTES = 16 * 2**20
#: The time grid ``k * step``, ``k <= round(duration / step)``, must end at ``duration`` to
#: within this fraction of the step (rounding of decimal inputs only: it was 1e-3 of the
#: duration, which let a 10 000-step run end 10 steps early or late, silently)
DURATION_STEP_TOL = 1e-6
#: Relative slack of the step comparisons (``reference.step <= solver.step``...), so that
#: values equal up to rounding are accepted.
_STEP_SLACK = 1e-9


class ScenarioError(ValueError):
    """A scenario file or override that breaks the contract: ``file: key.path: reason``."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _unit_quat(q: list[float]) -> list[float]:
    n = float(np.linalg.norm(q))
    if not 0.999 < n < 1.001:
        raise ValueError(f"quaternion [w, x, y, z] must have unit norm (got norm {n:.6g})")
    return [float(x) / n for x in q]


def _radians(v: float, what: str) -> float:
    """Refuse an angle that only makes sense in degrees (|v| > 2 pi), with the conversion."""
    if abs(v) > 2 * math.pi:
        raise ValueError(f"{what} = {v:g} is beyond 2 pi in magnitude: angles are in radians; "
                         f"did you mean {math.radians(v):.4f}? (radians({v:g} deg))")
    return v


def _inertia_moments(v) -> np.ndarray:
    """Principal moments of a symmetric 3x3 inertia (refused if it is not symmetric)."""
    J = np.array(v, dtype=float)
    if not np.allclose(J, J.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(J).max())):
        raise ValueError("inertia must be symmetric")
    return np.linalg.eigvalsh(J)


class Material(_Model):
    E: Num = Field(gt=0, description="Young's modulus, Pa")
    nu: Num = Field(gt=-1.0, lt=0.5, description="Poisson ratio")
    rho: Num = Field(gt=0, description="density, kg/m^3")


class Patch(_Model):
    """An interface or sensor location: a face of the component's bounding box, a point (with
    optional radius), a node of a user's FE model (``node``: its id) or a named node set of it
    (``group``, e.g. a mesh's physical group)."""
    face: Literal["x-", "x+", "y-", "y+", "z-", "z+"] | None = None
    point: Vec3 | None = None
    radius: Num | None = Field(default=None, gt=0, description="m; nodes within radius of the point")
    node: Int | None = None
    group: Str | None = None

    @model_validator(mode="after")
    def _one_of(self):
        given = [k for k in ("face", "point", "node", "group") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of 'face', 'point', 'node' or 'group'"
                             + (f" (got {', '.join(given)})" if given else ""))
        if self.radius is not None and self.point is None:
            raise ValueError("'radius' goes with 'point'")
        return self


class LumpedMass(_Model):
    """A lumped mass (battery, electronics, balance mass) at ``point`` (component frame), attached
    like a sensor: to the nodes within ``radius``, to ``node``, to a named node set ``group``,
    or by default to the nearest node and the nodes of the elements around it. It moves with the
    least-squares rigid fit of its patch (one 6-DOF node: with that node)."""
    point: Vec3
    mass: Num = Field(gt=0, description="kg")
    inertia: Mat3 = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    radius: Num | None = Field(default=None, gt=0)
    node: Int | None = None
    group: Str | None = None

    @field_validator("inertia")
    @classmethod
    def _psd(cls, v):
        ev = _inertia_moments(v)
        if ev.min() < -1e-12 * max(1.0, abs(ev).max()):
            raise ValueError(f"inertia must be positive semi-definite (eigenvalues {ev.tolist()})")
        return v

    @model_validator(mode="after")
    def _one_attachment(self):
        given = [k for k in ("radius", "node", "group") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"attach by at most one of 'radius', 'node' or 'group' (got {', '.join(given)})")
        return self

    # the attachment as a patch (sensor rules)
    @property
    def face(self):
        return None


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
    divisions: Annotated[list[Int], Field(min_length=3, max_length=3)]
    element: Literal["hex27", "hex8i", "hex8"] = "hex27"
    material: Str
    fixed_interface_modes: Int = Field(ge=0)
    interfaces: dict[str, Patch]
    sensors: dict[str, Patch] = {}
    masses: list[LumpedMass] = []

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

    @property
    def grid(self) -> tuple[int, int, int]:
        """Grid points per axis of the mesh (``sadacs.fe.box_mesh``): 2 d + 1 (hex27), d + 1."""
        order = 2 if self.element == "hex27" else 1
        return tuple(order * int(d) + 1 for d in self.divisions)

    @property
    def n_nodes(self) -> int:
        """Node count of the mesh, from the divisions alone (Python int: no overflow)."""
        px, py, pz = self.grid
        return px * py * pz


class RigidComponent(_Component):
    """A rigid component: mass properties only. Its interfaces are the points hinges attach to,
    so a body joined to nothing (a single rigid spacecraft) needs none."""
    shape: Literal["rigid"]
    mass: Num = Field(gt=0, description="kg")
    com: Vec3 = [0.0, 0.0, 0.0]
    inertia: Mat3
    interfaces: dict[str, Patch] = {}
    sensors: dict[str, Patch] = {}
    masses: list[LumpedMass] = []

    @field_validator("interfaces")
    @classmethod
    def _some_interface(cls, v):          # (overrides the flexible components' rule: none is fine)
        return v

    @field_validator("inertia")
    @classmethod
    def _spd(cls, v):
        ev = _inertia_moments(v)
        if not (np.all(np.isfinite(ev)) and np.isfinite(ev.sum())):
            raise ValueError(f"inertia entries too large: the principal moments overflow ({ev.tolist()})")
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


class _FileComponent(_Component):
    """A component from a user's FE model: what every such format shares."""
    fixed_interface_modes: Int = Field(ge=0)
    interfaces: dict[str, Patch]
    sensors: dict[str, Patch] = {}
    masses: list[LumpedMass] = []


class MatricesComponent(_FileComponent):
    """Assembled matrices: Matrix Market M and K (symmetric, free-free, SI) and a node table
    (one header line, then ``id,x,y,z`` per node), 3 or 6 DOF per node in node-table order.
    Paths are relative to the scenario file."""
    shape: Literal["matrices"]
    mass: Str
    stiffness: Str
    nodes: Str
    dofs_per_node: Literal[3, 6] = 3


class NastranComponent(_FileComponent):
    """A NASTRAN model: GRID coordinates from a bulk-data file ``bdf``, M and K from an OP4 file
    (``op4``) or a punch file of DMIG cards (``punch``), by matrix name (defaults: the g-set
    matrices MGG and KGG), read with pyNastran. Paths are relative to the scenario file."""
    shape: Literal["nastran"]
    bdf: Str
    op4: Str | None = None
    punch: Str | None = None
    mass: Str = "MGG"
    stiffness: Str = "KGG"

    @model_validator(mode="after")
    def _one_source(self):
        if (self.op4 is None) == (self.punch is None):
            raise ValueError("give exactly one of 'op4' or 'punch' (the file holding M and K)")
        return self


class MeshComponent(_FileComponent):
    """A solid mesh (tetrahedra or hexahedra; any format meshio reads, gmsh ``.msh`` among them)
    assembled with scikit-fem: ``element`` "tet10" (quadratic tetrahedra, default for tets),
    "tet4", "hex27" (default for hexes) or "hex8"; ``scale`` multiplies the file's coordinates
    (0.001 for a file in mm). Interfaces and sensors may name the mesh's physical groups."""
    shape: Literal["mesh"]
    file: Str
    material: Str
    element: Literal["auto", "tet10", "tet4", "hex27", "hex8"] = "auto"
    scale: Num = Field(default=1.0, gt=0)


class CraigBamptonComponent(_Component):
    """A Craig-Bampton model delivered by a structures team: reduced M and K (Matrix Market) over
    the 6 boundary DOF of each interface node (ux uy uz rx ry rz at its point, in the order of
    ``interfaces``) and the fixed-interface modal coordinates; ``coordinates`` says which come
    first. ``output``: the output transformation matrix (Matrix Market, 6 rows per sensor in the
    order of ``sensors``: [u, theta] at the sensor point). ``fixed_interface_modes``: how many of
    the modal coordinates to keep (lowest frequencies first; default all)."""
    shape: Literal["craig_bampton"]
    mass: Str
    stiffness: Str
    output: Str | None = None
    coordinates: Literal["boundary_first", "modes_first"] = "boundary_first"
    fixed_interface_modes: Int | None = Field(default=None, ge=0)
    interfaces: dict[str, Patch]
    sensors: dict[str, Patch] = {}

    @field_validator("interfaces", "sensors")
    @classmethod
    def _points_only(cls, v):
        for k, p in v.items():
            if p.point is None or p.radius is not None:
                raise ValueError(f"{k}: a Craig-Bampton model's interfaces and sensors are points "
                                 f"(where its boundary node / output point is)")
        return v


#: components read from files (their paths are relative to the scenario file)
FILE_KEYS = {"matrices": ("mass", "stiffness", "nodes"), "nastran": ("bdf", "op4", "punch"),
             "mesh": ("file",), "craig_bampton": ("mass", "stiffness", "output")}
SHAPES = ("box", "rigid", "matrices", "nastran", "mesh", "craig_bampton")

ComponentSpec = Annotated[Union[BoxComponent, RigidComponent, MatricesComponent, NastranComponent,
                                MeshComponent, CraigBamptonComponent], Field(discriminator="shape")]


class Body(_Model):
    name: Str
    component: Str
    position: Vec3 | None = None
    orientation: Quat | None = None
    velocity: Vec3 | None = None
    angular_velocity: Vec3 | None = None

    @field_validator("orientation")
    @classmethod
    def _q(cls, v):
        return None if v is None else _unit_quat(v)


class Hinge(_Model):
    name: Str
    inboard: Str
    outboard: Str
    sequence: Str = "123"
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

    @field_validator("angles")
    @classmethod
    def _rad(cls, v):
        for k, a in enumerate(v):
            _radians(a, f"initial angle {k + 1}")       # "angle 2 = 90 is beyond 2 pi ..."
        return v


class Profile(_Model):
    kind: Literal["step", "pulse", "bang_bang", "versine_bang_bang", "table"]
    peak: Num = 0.0
    start: Num = 0.0
    duration: Num | None = Field(default=None, gt=0)
    times: list[Num] | None = None
    values: list[Num] | None = None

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
    name: Str | None = None
    kind: Literal["gimbal_torque", "body_torque", "body_force"]
    hinge: Str | None = None
    axis: Int | None = Field(default=None, ge=1, le=3)
    body: Str | None = None
    sensor: Str | None = None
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
    angle: Num = 0.0
    rate: Num = 0.0
    start: Num = 0.0
    duration: Num = Field(default=1.0, gt=0)

    @field_validator("angle")
    @classmethod
    def _rad(cls, v):
        return _radians(v, "angle")


class Controller(_Model):
    name: Str | None = None
    kind: Literal["gimbal_pd", "attitude_pd", "inverse_inertia"]
    hinge: Str | None = None
    axis: Int | None = Field(default=None, ge=1, le=3)
    kp: Num = Field(default=0.0, ge=0)
    kd: Num = Field(default=0.0, ge=0)
    command: Command = Command(kind="hold")
    attitude: Quat = [1.0, 0.0, 0.0, 0.0]
    sampled: Bool = True      # gimbal_pd: false = an analog servo (continuous PD, see README)

    @model_validator(mode="after")
    def _fields(self):
        if self.kind in ("gimbal_pd", "inverse_inertia") and (self.hinge is None or self.axis is None):
            raise ValueError(f"a {self.kind} controller needs 'hinge' and 'axis'")
        return self


class Outputs(_Model):
    channels: list[Str] = []


class Solver(_Model):
    duration: Num = Field(default=10.0, gt=0)
    step: Num = Field(default=0.01, gt=0, description="output and control sample period, s")
    cutoff_hz: Num = Field(default=30.0, ge=0)
    retained_modes: Int | None = Field(default=None, ge=0, description="override cutoff_hz by a count")
    residual: Bool = True
    modal_damping: Num = Field(default=0.0, ge=0, lt=1)
    damping_model: Literal["system", "components"] = Field(
        default="system", description="system: modal_damping on every flexible system mode; components: on "
        "every body's modes clamped at its reference interface, projected on the system modes (the reference's)")
    update_threshold_deg: Num = Field(default=5.0, gt=0)
    mode_updates: Bool = True
    rigid_substeps: Int = Field(default=1, ge=1)
    flexible: Bool = Field(default=True, description="false: the rigid tree alone, no FB (an ablation)")
    inertial_loads: Bool = Field(
        default=False, description="true: the rigid motion's velocity-product (centrifugal and gyroscopic) "
        "inertial loads on the undeformed bodies drive the flexible model too; the paper omits them")


class Reference(_Model):
    step: Num | Literal["auto"] = 1e-4
    tolerance: Num = Field(default=1e-3, gt=0)
    min_step: Num = Field(default=1e-5, gt=0)

    @field_validator("step", mode="before")
    @classmethod
    def _pos(cls, v):
        if isinstance(v, str) and v == "auto":
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f'expected a positive number (s) or "auto", got {_describe(v)}')
        if not math.isfinite(v) or v <= 0:
            raise ValueError(f'step must be a positive finite number (s) or "auto", got {_describe(v)}')
        return float(v)


class Variant(_Model):
    """A named set of ``--set`` overrides shipped with the file (e.g. ``ci``: the CI size)."""
    description: Str = ""
    overrides: list[Str] = []

    @field_validator("overrides")
    @classmethod
    def _syntax(cls, v):
        for i, a in enumerate(v):
            try:
                _split_assignment(a)
            except ScenarioError as e:
                raise ValueError(f"entry {i}: {e}") from None
        return v


class Scenario(_Model):
    name: Str
    description: Str = ""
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

def _describe(v: Any) -> str:
    """A value as the user wrote it, for messages (short: containers by their kind only)."""
    if isinstance(v, bool):
        return f"the boolean {'true' if v else 'false'}"
    if isinstance(v, int):
        return f"the integer {v}"
    if isinstance(v, float):
        return f"the number {v!r}"
    if isinstance(v, str):
        s = v if len(v) <= 40 else v[:37] + "..."
        return f"the string {json.dumps(s)}"
    if isinstance(v, list):
        return f"an array of {len(v)} item{'s' if len(v) != 1 else ''}"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, (datetime, date, time)):
        return f"the date/time {v.isoformat()}"
    if isinstance(v, BaseModel):
        return "a table"
    return f"a {type(v).__name__}"


#: pydantic error types -> what the key expects (the message adds what it got)
_EXPECTED = {
    "float_type": "expected a number (an integer or a float; booleans and strings are not numbers)",
    "int_type": "expected an integer",
    "bool_type": "expected true or false",
    "string_type": "expected a string",
    "list_type": "expected an array",
    "dict_type": "expected a table",
    "model_type": "expected a table",
    "model_attributes_type": "expected a table",
    "finite_number": "expected a finite number (nan and inf are refused)",
}
_MAX_MESSAGES = 20


def _fmt_loc(loc) -> str:
    loc = list(loc)
    # the discriminated union of components puts the tag after the component's name
    if len(loc) >= 3 and loc[0] == "components" and loc[2] in SHAPES:
        del loc[2]
    return ".".join(_key(x) for x in loc)


def _key(k) -> str:
    """One part of a key path as written in TOML: bare if it can be, else quoted."""
    k = str(k)
    if k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k):
        return k
    return json.dumps(k)


_LINE_BREAKS = {ord(c): repr(c)[1:-1] for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"}


def _one_line(s: str) -> str:
    """A message line with the line breaks of user-given names and values escaped."""
    return s.translate(_LINE_BREAKS)


def _fmt_error(err: dict) -> str:
    kind, msg = err["type"], err["msg"]
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "missing: this key is required"
    if kind == "value_error":
        return msg.removeprefix("Value error, ")
    if kind == "union_tag_not_found":
        return f"missing: this key is required (one of {', '.join(map(json.dumps, SHAPES))})"
    if kind == "union_tag_invalid":
        return f"unknown shape {err.get('ctx', {}).get('tag')!r}; expected one of {', '.join(map(json.dumps, SHAPES))}"
    got = _describe(err.get("input"))
    if kind in _EXPECTED:
        return f"{_EXPECTED[kind]}, got {got}"
    return f"{msg} (got {got})"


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


def _short(text: str, n: int = 60) -> str:
    return repr(text if len(text) <= n else text[: n - 3] + "...")


def _split_assignment(assignment) -> tuple[list[str], Any]:
    """``KEY=VALUE`` -> (key parts, parsed TOML value), or ScenarioError with the reason."""
    if not isinstance(assignment, str):
        raise ScenarioError(f"--set {_describe(assignment)}: expected a string KEY=VALUE")
    if "=" not in assignment:
        raise ScenarioError(f"--set {_short(assignment)}: expected KEY=VALUE (e.g. solver.step=0.01)")
    key, text = assignment.split("=", 1)
    parts = [p.strip() for p in key.split(".")]
    key = ".".join(parts)
    if not all(parts):
        raise ScenarioError(f"--set {_short(assignment)}: empty key or key part in {key!r}; KEY is a "
                            f"dotted path such as solver.step or loads.0.profile.peak")
    text = text.strip()
    if not text:
        raise ScenarioError(f"--set {key}: no value after '='; VALUE is a TOML value "
                            f"(3, 2.5, true, \"text\", [1, 2, 3])")
    try:
        doc = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"--set {key}: value {_short(text)} is not a TOML value ({e}); strings "
                            f"need quotes: {key}=\"...\"") from None
    except RecursionError:
        raise ScenarioError(f"--set {key}: value nested too deeply for the TOML parser") from None
    if set(doc) != {"v"}:
        raise ScenarioError(f"--set {key}: value {_short(text)} is more than one TOML value")
    return parts, doc["v"]


def apply_override(raw: dict, assignment: str) -> None:
    """Apply one ``KEY=VALUE`` override in place; VALUE is a TOML value. Entries of arrays
    (``bodies``, ``hinges``, ``loads``, ``controllers``, ...) are addressed by index or by name;
    missing tables on the way are created (the validation then names an unknown key)."""
    try:
        _set(raw, *_split_assignment(assignment))
    except ScenarioError as e:
        raise ScenarioError(_one_line(str(e))) from None


def _set(raw: dict, parts: list[str], value) -> None:
    key = ".".join(parts)
    node = raw
    try:
        for depth, part in enumerate(parts):
            path = ".".join(parts[: depth + 1])
            last = depth == len(parts) - 1
            if isinstance(node, list):
                i = _list_index(node, part, path)
                if last:
                    node[i] = value
                else:
                    node = node[i]
            elif isinstance(node, dict):
                if last:
                    node[part] = value
                elif part not in node and parts[depth + 1].lstrip("-").isdigit():
                    # an element of an array the file leaves at its default: there is no array to
                    # index (it would become a table, refused as "expected an array")
                    raise ScenarioError(
                        f"--set {key}: {path} is not given in the file (it has its default), so one of "
                        f"its elements cannot be set alone: give the whole array, e.g. --set {path}=[...]")
                else:
                    node = node.setdefault(part, {})
            else:
                inside = ".".join(parts[:depth])
                raise ScenarioError(f"--set {key}: {inside} is {_describe(node)}, not a table or an "
                                    f"array: no key {'.'.join(parts[depth:])!r} can be set inside it")
    except KeyError as e:
        raise ScenarioError(f"--set {key}: {e.args[0]}") from None


_TOML_CACHE: dict = {}


def _read_toml(path: Path) -> dict:
    """The file's TOML document (a fresh copy: callers apply overrides to it in place), or a
    ScenarioError naming the file and what is wrong with it. Parsed documents are kept by path,
    modification time and size (a sweep reads the same file for every point: parsing costs ~8x
    the copy)."""
    try:
        st = path.stat()
        key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    except (OSError, ValueError):
        key = None
    hit = _TOML_CACHE.get(key) if key is not None else None
    if hit is None:
        hit = _parse_toml_file(path)
        if key is not None:
            if len(_TOML_CACHE) >= 32:
                _TOML_CACHE.pop(next(iter(_TOML_CACHE)))
            _TOML_CACHE[key] = hit
    return copy.deepcopy(hit)


def _parse_toml_file(path: Path) -> dict:
    try:
        is_dir = path.is_dir()
    except (OSError, ValueError):
        is_dir = False
    if is_dir:
        raise ScenarioError(f"{path}: is a directory, not a scenario file")
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: is a directory, not a scenario file") from None
    except (OSError, ValueError) as e:       # permissions, a path with a NUL byte, ...
        raise ScenarioError(f"{path}: cannot read the scenario file ({getattr(e, 'strerror', None) or e})") from None
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(f"{path}: larger than {MAX_FILE_BYTES // 2**20} MiB; a scenario file is a few "
                            f"kB of TOML (is this the right file?)")
    nul = data.find(b"\0")
    if nul >= 0:
        raise ScenarioError(f"{path}: a binary file (NUL byte at offset {nul}), not a TOML scenario")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{path}: not UTF-8 text (invalid byte 0x{data[e.start]:02x} at offset "
                            f"{e.start}); TOML files are UTF-8") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: not valid TOML here: arrays or inline tables nested too deeply "
                            f"for the TOML parser") from None
    if not raw:
        raise ScenarioError(f"{path}: the file is empty (no keys); a scenario needs at least name, "
                            f"[components.NAME] and [[bodies]]")
    return raw


def _variant_overrides(raw: dict, variant: str, path: Path) -> list[str]:
    vname = _one_line(_key(variant))
    vs = raw.get("variants", {})
    if not isinstance(vs, dict):
        raise ScenarioError(f"{path}: variants: expected a table of named variants ([variants.NAME]), "
                            f"got {_describe(vs)}")
    if variant not in vs:
        raise ScenarioError(f"{path}: variants.{vname}: no such variant (defined: {sorted(vs)})")
    v = vs[variant]
    if not isinstance(v, dict):
        raise ScenarioError(f"{path}: variants.{vname}: expected a table (description, overrides), "
                            f"got {_describe(v)}")
    ov = v.get("overrides", [])
    if not isinstance(ov, list):
        raise ScenarioError(f"{path}: variants.{vname}.overrides: expected an array of strings "
                            f"\"KEY=VALUE\", got {_describe(ov)}")
    for i, a in enumerate(ov):
        if not isinstance(a, str):
            raise ScenarioError(f"{path}: variants.{vname}.overrides.{i}: expected a string "
                                f"\"KEY=VALUE\", got {_describe(a)}")
    return ov


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = (),
                  variant: str | None = None) -> Scenario:
    """Read, apply a shipped variant's overrides (``[variants.NAME]``), then ``overrides``, and
    validate (:func:`parse_scenario` with ``clip_modes=False``: a file may not ask for more
    fixed-interface modes than a component has). Raises :class:`ScenarioError` naming file, key
    and reason; builds no mesh."""
    path = Path(path)
    raw = _read_toml(path)
    if variant is not None:
        vname = _one_line(_key(variant))
        for i, a in enumerate(_variant_overrides(raw, variant, path)):
            try:
                apply_override(raw, a)
            except ScenarioError as e:
                raise ScenarioError(f"{path}: variants.{vname}.overrides.{i}: {e}") from None
    if isinstance(overrides, str):
        overrides = [overrides]
    for a in overrides:
        try:
            apply_override(raw, a)
        except ScenarioError as e:
            raise ScenarioError(f"{path}: {e}") from None
    _resolve_paths(raw, path.parent)
    return parse_scenario(raw, source=str(path), clip_modes=False)


def file_digests(sc: "Scenario") -> dict:
    """sha256 of every file a scenario's components read (component -> key -> digest): the
    content a cache key must cover, since the scenario names the files only."""
    from .fe_import import file_digest
    out = {}
    for cname, c in sc.components.items():
        for k in FILE_KEYS.get(c.shape, ()):
            f = getattr(c, k, None)
            if f is not None:
                out.setdefault(cname, {})[k] = file_digest(f) if Path(f).is_file() else None
    return out


def _resolve_paths(raw: dict, base: Path) -> None:
    """Make the file paths of components read from files (:data:`FILE_KEYS`) absolute, relative
    to the scenario file's folder (a scenario given as a dict: relative to the working folder)."""
    comps = raw.get("components") if isinstance(raw, dict) else None
    if not isinstance(comps, dict):
        return
    for c in comps.values():
        if not isinstance(c, dict) or not isinstance(c.get("shape"), str) or c["shape"] not in FILE_KEYS:
            continue
        for k in FILE_KEYS[c["shape"]]:
            v = c.get(k)
            if isinstance(v, str) and v and not Path(v).is_absolute():
                c[k] = str((base / v).resolve())


def parse_scenario(raw: dict, source: str = "<scenario>", *, clip_modes: bool = True) -> Scenario:
    """Validate a parsed TOML document (see :func:`load_scenario`); builds no mesh.

    clip_modes : True (the default for Python callers): ``fixed_interface_modes`` above a
        component's interior degrees of freedom means all of them (the reduction keeps what
        exists). False (files and ``--set``): refused, naming both numbers.
    """
    with np.errstate(all="ignore"):          # huge finite numbers overflow to inf: refused, not warned
        return _parse(raw, source, clip_modes)


def _parse(raw, source, clip_modes) -> Scenario:
    try:
        sc = Scenario.model_validate(raw)
    except ValidationError as e:
        errs = e.errors()
        msgs = []
        for err in errs[:_MAX_MESSAGES]:
            loc = _fmt_loc(err["loc"])
            if err["type"] in ("union_tag_not_found", "union_tag_invalid"):    # the components' shape
                loc += ".shape"
            msgs.append(f"{source}: {loc}: {_one_line(_fmt_error(err))}")
        if len(errs) > _MAX_MESSAGES:
            msgs.append(f"{source}: ... and {len(errs) - _MAX_MESSAGES} more problems")
        raise ScenarioError("\n".join(msgs)) from None
    problems = check_limits(sc, clip_modes=clip_modes) or check_references(sc)
    if problems:
        raise ScenarioError("\n".join(f"{source}: {_one_line(p)}" for p in problems))
    return sc


# ---------------------------------------------------------------------------------------------
# time grid, sizes and mode counts: what would not run as written, or not fit the machine
# ---------------------------------------------------------------------------------------------

def _bytes(n: float) -> str:
    for unit, f in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if n >= f:
            return f"{n / f:.3g} {unit}"
    return f"{n:.0f} B"


def _grid_axes(c: BoxComponent) -> list[np.ndarray]:
    """Node coordinates per axis, exactly as ``sadacs.fe.box_mesh`` computes them."""
    return [c.corner[a] + c.size[a] * np.linspace(0.0, 1.0, p) for a, p in enumerate(c.grid)]


def _grid_distance(axes: list[np.ndarray], point) -> np.ndarray:
    """|node - point| on the grid (px, py, pz), summed in the order ``np.linalg.norm`` sums."""
    sx, sy, sz = ((ax - point[a]) ** 2 for a, ax in enumerate(axes))
    return np.sqrt((sx[:, None, None] + sy[None, :, None]) + sz[None, None, :])


def interface_node_count(c: BoxComponent) -> int:
    """Nodes of the box mesh on some interface patch (the union), from the node grid alone:
    the same node sets as ``sadacs.components.box_component`` (faces within 1e-9 m of the
    plane, points with a radius, a point's nearest node with the elements around it)."""
    grid = c.grid
    order = 2 if c.element == "hex27" else 1
    axes = _grid_axes(c)
    on = np.zeros(grid, dtype=bool)                 # [ix, iy, iz]
    for p in c.interfaces.values():
        if p.face is not None:
            a = "xyz".index(p.face[0])
            ax = axes[a]
            plane = ax.max() if p.face[1] == "+" else ax.min()
            idx: list = [slice(None)] * 3
            idx[a] = np.abs(ax - plane) <= 1e-9
            on[tuple(idx)] = True
            continue
        d = _grid_distance(axes, p.point)
        if p.radius is not None:
            on |= d <= p.radius
            continue
        k = int(np.argmin(d.ravel(order="F")))      # node id ix + px (iy + py iz): x fastest
        i = np.unravel_index(k, grid, order="F")
        box = []
        for a in range(3):                          # the elements holding node i: per axis, cells e
            n_div = int(c.divisions[a])             # with order e <= i <= order e + order
            e_lo = max(0, -(-(int(i[a]) - order) // order))
            e_hi = min(n_div - 1, int(i[a]) // order)
            box.append(slice(order * e_lo, order * e_hi + order + 1))
        on[tuple(box)] = True
    return int(on.sum())


def check_limits(sc: Scenario, clip_modes: bool = True) -> list[str]:
    """The time grid, the sizes and the mode counts; returns messages ``key.path: reason``."""
    out: list[str] = []
    D, h = sc.solver.duration, sc.solver.step
    ratio = D / h
    if h > D * (1 + _STEP_SLACK):
        out.append(f"solver.step: {h:g} s is longer than solver.duration = {D:g} s; the step is the "
                   f"output and control sample period, at most the duration")
    elif ratio + 1 > MAX_SAMPLES:
        cols = 1 + sum(len(channel_columns(ch)) for ch in sc.outputs.channels)
        out.append(f"solver.step: duration {D:g} s / step {h:g} s = {ratio + 1:.3g} output samples, above "
                   f"the limit of {MAX_SAMPLES:.3g}: the output table alone would take "
                   f"{_bytes((ratio + 1) * cols * 8)} ({cols} columns) and the run at least "
                   f"{ratio:.3g} integration steps; use a longer step or a shorter duration")
    else:
        n = round(ratio)
        if abs(n * h - D) > DURATION_STEP_TOL * h:
            out.append(f"solver.duration: {D:g} s is not a whole number of solver.step = {h:g} s "
                       f"({ratio:.4g} steps): the samples k * step would end at t = {n * h:g} s; "
                       f"make the duration a multiple of the step")
    r = sc.reference
    if r.step != "auto":
        if r.step > h * (1 + _STEP_SLACK):
            out.append(f"reference.step: {r.step:g} s is longer than solver.step = {h:g} s; the reference "
                       f"integrates at most one sample interval per step, so it would silently run at "
                       f"{h:g} s: give a reference.step <= solver.step")
        if r.min_step > r.step * (1 + _STEP_SLACK):
            out.append(f"reference.min_step: {r.min_step:g} s is larger than reference.step = {r.step:g} s; "
                       f"step refinement starts at reference.step and halves it down to min_step")
    elif r.min_step > h / 8 * (1 + _STEP_SLACK):
        out.append(f"reference.min_step: {r.min_step:g} s leaves \"auto\" no refinement: it starts at "
                   f"solver.step / 4 = {h / 4:g} s and needs at least one halving (to {h / 8:g} s) to measure a "
                   f"change; give a reference.min_step <= {h / 8:g} s")
    for cname, c in sc.components.items():
        if not isinstance(c, BoxComponent):
            continue
        n = c.n_nodes
        if n > MAX_NODES:
            k = 27 if c.element == "hex27" else 8
            ne = math.prod(int(d) for d in c.divisions)
            out.append(f"components.{cname}.divisions: {list(c.divisions)} {c.element} elements give "
                       f"{n:,} nodes ({3 * n:,} degrees of freedom), above the limit of {MAX_NODES:,} "
                       f"nodes per component (about what a sparse factorisation of K fits in this "
                       f"machine's 24 GiB: ~20 GB at the limit); the mesh arrays alone would take "
                       f"{_bytes(n * 24 + ne * k * 8)}. Use fewer divisions")
            continue
        if not clip_modes:
            interior = n - interface_node_count(c)
            if c.fixed_interface_modes > 3 * interior:
                out.append(f"components.{cname}.fixed_interface_modes: {c.fixed_interface_modes} asked, but "
                           f"component {cname!r} has only {3 * interior} interior degrees of freedom "
                           f"({interior} of its {n} nodes on no interface, x 3), so at most "
                           f"{3 * interior} fixed-interface modes exist")
    return out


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
        if isinstance(c, (BoxComponent, MeshComponent)) and c.material not in sc.materials:
            out.append(f"components.{cname}.material: unknown material {c.material!r} "
                       f"(defined: {sorted(sc.materials)})")
        if isinstance(c, (BoxComponent, RigidComponent)):
            for kind in ("interfaces", "sensors", "masses"):
                items = getattr(c, kind).items() if kind != "masses" else enumerate(c.masses)
                for pname, p in items:
                    where = f"components.{cname}.{kind}.{pname}"
                    if p.node is not None or p.group is not None:
                        out.append(f"{where}: 'node' and 'group' name nodes of a user's FE model; "
                                   f"a {c.shape} component takes {'a face or ' if c.shape == 'box' else ''}a point")
                    elif isinstance(c, BoxComponent):
                        out += _patch_in_box(c, p, where)
        for k in FILE_KEYS.get(c.shape, ()):
            f = getattr(c, k, None)
            if f is not None and not Path(f).is_file():
                out.append(f"components.{cname}.{k}: {f!r} is not a file"
                           + ("" if Path(f).is_absolute() else " (paths are relative to the scenario file)"))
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
