"""The plant description of a scenario, built once and shared by the fast loop, the linear model
and both references: the channels parsed into typed objects, the input and output layouts with
their maps at a merged configuration, and the open-loop terms (load profiles, servo set points,
inverse-inertia feed-forward) as typed objects with ``value(t)`` and their breakpoints.

Inputs ``u`` (n_in,): ``[gimbal torques on the free axes (n_free) | root wrench (6: force,
torque, root frame at its origin) | one wrench (6) per (body, sensor) a load acts at | with
solver.inertial_loads, 12 per body: its rigid motion's velocity-product acceleration field
(sadacs.inertial), which only the flexible model reads]``.
Outputs ``y`` (n_out,) of the flexible model: ``[flexible angle of every free axis (n_free) |
6 rows (motion [u, theta]) per sensor with a pos/rot channel | 3 rows (elastic displacement)
per sensor with a disp channel | 6 rows of the root's origin motion if an attitude controller
reads it]``.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .components import transport
from .loads import command_breakpoints, command_value, profile_breakpoints, profile_value
from .memo import by_identity

#: load profiles constant between their breakpoints
CONSTANT_PROFILES = ("step", "pulse", "bang_bang")


# ---------------------------------------------------------------------------------------------
# channels
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Channel:
    """One output channel (SCENARIOS.md, "Output channels"), parsed once.

    kind : "hinge" | "body" | "sensor". owner : the hinge's or body's name. sensor : the sensor
    (sensor channels). quantity : hinge "angle" | "rigid" | "rate"; body "attitude" | "rate";
    sensor "pos" | "rot" | "disp". axis : 1..3 for hinge channels (position in the sequence)."""
    name: str
    kind: str
    owner: str
    quantity: str
    sensor: str | None = None
    axis: int | None = None

    @property
    def columns(self) -> list[str]:
        """The channel's columns in the output table."""
        if self.kind == "hinge":
            return [self.name]
        if self.quantity == "attitude":
            return [f"{self.name}.{c}" for c in "wxyz"]
        return [f"{self.name}.{c}" for c in "xyz"]


def parse_channel(name: str) -> Channel:
    """``hinge.<h>.<angle|rigid|rate><k>``, ``body.<b>.<attitude|rate>``,
    ``sensor.<b>.<s>.<pos|rot|disp>`` (names validated by the scenario schema)."""
    p = name.split(".")
    if p[0] == "hinge" and len(p) == 3:
        return Channel(name, "hinge", p[1], p[2].rstrip("0123456789"), axis=int(p[2][-1]))
    if p[0] == "body" and len(p) == 3:
        return Channel(name, "body", p[1], p[2])
    if p[0] == "sensor" and len(p) == 4:
        return Channel(name, "sensor", p[1], p[3], sensor=p[2])
    raise ValueError(f"not an output channel: {name!r}")


# ---------------------------------------------------------------------------------------------
# input and output layouts
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class InputLayout:
    """Columns of u. wrench_pairs : (body, sensor) of each body wrench, in order. inertial : the
    bodies (system indices) whose velocity-product acceleration field is an input (12 columns
    each, :mod:`sadacs.inertial`), empty unless ``solver.inertial_loads``."""
    n_free: int
    wrench_pairs: tuple[tuple[str, str], ...]
    inertial: tuple[int, ...] = ()

    @property
    def i_root(self) -> int:
        return self.n_free

    @property
    def i_inertial(self) -> int:
        """First column of the inertial-field inputs."""
        return self.n_free + 6 + 6 * len(self.wrench_pairs)

    @property
    def n_in(self) -> int:
        return self.i_inertial + 12 * len(self.inertial)

    def wrench(self, j: int) -> int:
        """First column of the j-th body wrench."""
        return self.i_root + 6 + 6 * j

    def input_map(self, system, merged) -> np.ndarray:
        """B (nx, n_in): generalised merged-model forces of unit inputs."""
        B = np.zeros((merged.nx, self.n_in))
        B[merged.theta_index, np.arange(self.n_free)] = 1.0
        for c0, b, A in _cached(self, system, self._body_maps):
            B[:, c0:c0 + A.shape[0]] = merged.L[b].T @ A.T
        return B

    def _body_maps(self, system) -> list:
        """(first column, body, (6, n_b) body-coordinate map) of the root motion and each wrench:
        what input_map does not owe to the configuration."""
        root = system.order[0]
        out = [(self.i_root, root, origin_map(system, root))]
        for j, (bname, sname) in enumerate(self.wrench_pairs):
            b = system.body_index(bname)
            c = system.comps[b]
            out.append((self.wrench(j), b, c.sensor_maps[c.sensor_index(sname)]))
        for j, b in enumerate(self.inertial):
            # the field's inertia forces -accel_loads @ w on the body's coordinates
            out.append((self.i_inertial + 12 * j, b, -system.comps[b].accel_loads.T))
        return out


_MAPS: dict = {}


def _cached(layout, system, build) -> list:
    """``build(system)``, kept per (layout, system) pair (both immutable)."""
    return by_identity(_MAPS, (layout, system), lambda: build(system))


def origin_map(system, b) -> np.ndarray:
    """(6, n_b): flexible motion of body b's frame origin, through its reference interface."""
    c = system.comps[b]
    if c.rigid:
        return np.eye(6)
    i = system.reference_interface[b]
    return transport(-c.interface_points[i]) @ c.interface_maps[i]


@dataclass(frozen=True)
class OutputLayout:
    """Rows of the flexible model's output y and the table's columns.

    sensor_rows : (body, sensor) -> first of 6 rows (motion). disp_rows : (body, sensor) -> first
    of 3 rows (elastic displacement relative to the body frame). root_rows : first of 6 rows of
    the root's origin motion, or None."""
    n_free: int
    channels: tuple[Channel, ...]
    sensor_rows: dict
    disp_rows: dict
    root_rows: int | None
    n_out: int

    @property
    def columns(self) -> list[str]:
        return [c for ch in self.channels for c in ch.columns]

    @property
    def names(self) -> list[str]:
        return [ch.name for ch in self.channels]

    def output_map(self, system, merged) -> np.ndarray:
        """C (n_out, nx)."""
        C = np.zeros((self.n_out, merged.nx))
        C[np.arange(self.n_free), merged.theta_index] = 1.0
        for r0, b, A in _cached(self, system, self._body_maps):
            C[r0:r0 + A.shape[0]] = (merged.L[b].T @ A.T).T
        return C

    def _body_maps(self, system) -> list:
        """(first row, body, (k, n_b) body-coordinate map) of every output block: a sensor's
        motion (6), a sensor's elastic displacement relative to its body frame (3), the root
        frame's motion (6); what output_map does not owe to the configuration."""
        out = []
        for (bname, sname), r0 in self.sensor_rows.items():
            b = system.body_index(bname)
            c = system.comps[b]
            out.append((r0, b, c.sensor_maps[c.sensor_index(sname)]))
        for (bname, sname), r0 in self.disp_rows.items():
            b = system.body_index(bname)
            c = system.comps[b]
            if c.rigid:
                continue
            k = c.sensor_index(sname)
            i = system.reference_interface[b]
            rel = c.sensor_maps[k] - transport(c.sensor_points[k] - c.interface_points[i]) @ c.interface_maps[i]
            out.append((r0, b, rel[:3]))
        if self.root_rows is not None:
            root = system.order[0]
            out.append((self.root_rows, root, origin_map(system, root)))
        return out


def input_layout(system, sc) -> InputLayout:
    pairs = []
    for ld in sc.loads:
        if ld.kind != "gimbal_torque" and (ld.body, ld.sensor) not in pairs:
            pairs.append((ld.body, ld.sensor))
    inertial = tuple(range(len(system.comps))) if sc.solver.inertial_loads and system.flexible else ()
    return InputLayout(system.n_free, tuple(pairs), inertial)


def output_layout(system, sc) -> OutputLayout:
    channels = tuple(parse_channel(c) for c in sc.outputs.channels)
    n = system.n_free                     # flexible angle of every free axis
    sensor_rows, disp_rows = {}, {}
    for ch in channels:
        if ch.kind != "sensor":
            continue
        key = (ch.owner, ch.sensor)
        if ch.quantity in ("pos", "rot") and key not in sensor_rows:
            sensor_rows[key] = n
            n += 6
        if ch.quantity == "disp" and key not in disp_rows:
            disp_rows[key] = n
            n += 3
    root_rows = None
    if any(c.kind == "attitude_pd" for c in sc.controllers):
        root_rows = n
        n += 6
    return OutputLayout(system.n_free, channels, sensor_rows, disp_rows, root_rows, n)


# ---------------------------------------------------------------------------------------------
# open-loop terms: u_open(t) = sum_terms value(t) * column
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ProfileLoad:
    """A scenario load: its profile times the unit column (the gimbal axis, or the body
    wrench's force/torque direction scaled by the load's vector). ``index``: its position in
    ``scenario.loads``."""
    index: int
    load: object
    column: np.ndarray

    def value(self, t):
        return profile_value(self.load.profile, t)

    def breakpoints(self) -> list[float]:
        return profile_breakpoints(self.load.profile)

    @property
    def constant_between_breakpoints(self) -> bool:
        return self.load.profile.kind in CONSTANT_PROFILES


@dataclass(frozen=True)
class ServoSetpoint:
    """An analog servo's set-point torque ``kp (theta0 + angle_c(t)) + kd rate_c(t)`` on its
    axis (its ``-kp theta - kd theta_dot`` part is the hinge's spring and damper)."""
    controller: object
    theta0: float
    column: np.ndarray

    def value(self, t):
        ang, rate, _ = command_value(self.controller.command, t)
        return self.controller.kp * (self.theta0 + ang) + self.controller.kd * rate

    def breakpoints(self) -> list[float]:
        return command_breakpoints(self.controller.command)

    constant_between_breakpoints = False


@dataclass(frozen=True)
class InertiaFeedForward:
    """The paper's test input: a commanded gimbal acceleration distributed over all bodies by
    the rigid inertia at t = 0, ``M(q0) e_k a_c(t)`` (column = ``M(q0) e_k`` in input order)."""
    controller: object
    column: np.ndarray

    def value(self, t):
        return command_value(self.controller.command, t)[2]

    def breakpoints(self) -> list[float]:
        return command_breakpoints(self.controller.command)

    constant_between_breakpoints = False


def open_loop_terms(system, sc, inputs: InputLayout, mass_matrix0=None) -> tuple:
    """The scenario's open-loop terms, loads first (in scenario order), then servo set points,
    then inverse-inertia feed-forwards. ``mass_matrix0``: M(q0) of the rigid tree (needed only
    with an ``inverse_inertia`` controller; a callable returning it)."""
    terms = []
    for n, ld in enumerate(sc.loads):
        col = np.zeros(inputs.n_in)
        if ld.kind == "gimbal_torque":
            h = system.hinge_index(ld.hinge)
            col[system.hinges[h].free_index[ld.axis - 1]] = 1.0
        else:
            j = inputs.wrench(inputs.wrench_pairs.index((ld.body, ld.sensor)))
            v = np.asarray(ld.vector, float)
            if ld.kind == "body_force":
                col[j:j + 3] = v
            else:
                col[j + 3:j + 6] = v
        terms.append(ProfileLoad(n, ld, col))
    for c in sc.controllers:
        if c.kind == "gimbal_pd" and not c.sampled:
            h = system.hinge_index(c.hinge)
            col = np.zeros(inputs.n_in)
            col[system.hinges[h].free_index[c.axis - 1]] = 1.0
            terms.append(ServoSetpoint(c, float(sc.hinges[h].angles[c.axis - 1]), col))
    ii = [c for c in sc.controllers if c.kind == "inverse_inertia"]
    if ii:
        Mq = mass_matrix0()
        for c in ii:
            h = system.hinge_index(c.hinge)
            k = system.hinges[h].free_index[c.axis - 1]
            col = np.zeros(inputs.n_in)
            gen = Mq[:, 6 + k]                    # M(q0) e_k: forces for a unit acceleration
            col[inputs.i_root:inputs.i_root + 6] = gen[:6]
            col[:system.n_free] = gen[6:]
            terms.append(InertiaFeedForward(c, col))
    return tuple(terms)


@dataclass(frozen=True)
class Plant:
    """Everything the loops and the references share about one scenario's inputs and outputs."""
    inputs: InputLayout
    outputs: OutputLayout
    terms: tuple
    breakpoints: np.ndarray

    @property
    def loads(self) -> tuple:
        """The :class:`ProfileLoad` terms (one per scenario load, in order)."""
        return tuple(t for t in self.terms if isinstance(t, ProfileLoad))

    def u_open(self, t) -> np.ndarray:
        """Open-loop inputs (len(t), n_in) at times t (array)."""
        t = np.atleast_1d(np.asarray(t, float))
        if not self.terms:
            return np.zeros((len(t), self.inputs.n_in))
        # one product (len(t), n_terms) @ (n_terms, n_in): a table of 4096 RK steps summed term
        # by term through outer products took 2.5 ms for one term, the product 0.5 ms
        V = np.empty((len(t), len(self.terms)))
        for j, term in enumerate(self.terms):
            V[:, j] = term.value(t)
        return V @ self._columns

    @cached_property
    def _columns(self) -> np.ndarray:
        return np.array([term.column for term in self.terms], float).reshape(len(self.terms), self.inputs.n_in)

    def drives(self, cols) -> bool:
        """Whether any open-loop term acts on the input columns ``cols`` (slice or indices)."""
        return any(np.any(term.column[cols] != 0) for term in self.terms)


def build_plant(system, sc, mass_matrix0=None) -> Plant:
    inputs = input_layout(system, sc)
    terms = open_loop_terms(system, sc, inputs, mass_matrix0)
    bps = sorted({b for term in terms for b in term.breakpoints()})
    return Plant(inputs, output_layout(system, sc), terms, np.array(bps, float))
