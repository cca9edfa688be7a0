"""The system: a scenario with its components built and reduced, its tree laid out.

``build_system(scenario)`` does the configuration-independent work once (FE assembly and
Craig-Bampton reduction through the cache, tree order, hinge frames, free-axis numbering,
the rigid tree for the RB solver). Everything that depends on gimbal angles (merge, modes)
takes this object and a configuration.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .components import FEComponent, box_component, imported_component, rigid_component
from .craig_bampton import (ReducedComponent, canonical_json, delivered_component, reduce_cached,
                            reduce_rigid)
from .gimbal import sequence_axes
from .rotations import quat_to_matrix
from .scenario import (BoxComponent, CraigBamptonComponent, MatricesComponent, MeshComponent,
                       NastranComponent, RigidComponent, Scenario)


@dataclass(frozen=True)
class HingeData:
    """A hinge in array form.

    p_body, q_body : body indices (inboard, outboard).
    port : interface index on the p body; inboard : interface index on the q body.
    p_triad : (3, 3) R_{p <- ptriad}; q_triad : (3, 3) R_{q <- qtriad} (component frames).
    axes : (3,) zero-based Euler axes; free : (3,) bool.
    angles, rates : (3,) rad, rad/s initial values; stiffness, damping : (3,) per axis (springs,
        dampers and the gains of analog servos on that axis).
    free_index : (3,) int, global index of each free axis among all free axes (-1 if locked).
    """
    name: str
    p_body: int
    q_body: int
    port: int
    inboard: int
    p_triad: np.ndarray
    q_triad: np.ndarray
    sequence: str
    axes: tuple[int, int, int]
    free: np.ndarray
    angles: np.ndarray
    rates: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    free_index: np.ndarray

    @property
    def n_free(self) -> int:
        return int(self.free.sum())


@dataclass(frozen=True)
class System:
    """scenario; comps: reduced model of each body (index = body index); order: bodies, root
    first, parents before children; hinge_of: hinge index of each body's inboard hinge (-1 for the
    root); hinges: HingeData per scenario hinge; free_axes: (hinge index, axis) per global free
    axis; reference_interface: interface index defining each body's reference frame."""
    scenario: Scenario
    comps: tuple[ReducedComponent, ...]
    order: tuple[int, ...]
    hinge_of: tuple[int, ...]
    hinges: tuple[HingeData, ...]
    free_axes: tuple[tuple[int, int], ...]
    reference_interface: tuple[int, ...]
    stats: dict = field(default_factory=dict)

    @property
    def n_bodies(self) -> int:
        return len(self.comps)

    @property
    def n_free(self) -> int:
        return len(self.free_axes)

    @property
    def flexible(self) -> bool:
        return any(not c.rigid for c in self.comps)

    def hinge_index(self, name: str) -> int:
        return next(i for i, h in enumerate(self.hinges) if h.name == name)

    def body_index(self, name: str) -> int:
        return self.scenario.body_index(name)

    def initial_angles(self) -> np.ndarray:
        """(n_hinges, 3) rad."""
        return np.array([h.angles for h in self.hinges]).reshape(-1, 3)


def fe_component(cname: str, sc: Scenario) -> FEComponent | None:
    """The finite-element model of component ``cname``: built (box), or read from the user's
    files (matrices, NASTRAN, solid mesh) and checked; None for a rigid component and for a
    delivered Craig-Bampton model (already reduced, no nodal model)."""
    spec = sc.components[cname]
    where = f"components.{cname}"
    if isinstance(spec, BoxComponent):
        return box_component(cname, spec, sc.materials[spec.material])
    if isinstance(spec, MatricesComponent):
        from .fe_import import read_matrices
        return imported_component(cname, read_matrices(spec, where), spec, where)
    if isinstance(spec, NastranComponent):
        from .nastran import read_nastran
        key = "op4" if spec.op4 is not None else "punch"
        fe_model = _read(lambda: read_nastran(spec.bdf, op4=spec.op4, punch=spec.punch, mass=spec.mass,
                                              stiffness=spec.stiffness), f"{where}.bdf / {key}",
                         f"{spec.bdf}, {getattr(spec, key)}")    # (the reader does not say which file failed)
        return imported_component(cname, fe_model, spec, where)
    if isinstance(spec, MeshComponent):
        from .mesh_import import read_mesh
        mat = sc.materials[spec.material]
        fe_model = _read(lambda: read_mesh(spec.file, mat.E, mat.nu, mat.rho, element=spec.element, scale=spec.scale),
                         f"{where}.file", spec.file)
        return imported_component(cname, fe_model, spec, where)
    return None


def _read(fn, where: str, files: str):
    """A reader's result; any failure of the file (a parser's own exception types included) as a
    ValueError naming the key and the file, so that the command line refuses it (exit 2)."""
    try:
        return fn()
    except ImportError:
        raise
    except Exception as e:          # noqa: BLE001 - whatever the third-party reader raises
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{where}: {files}: {msg}") from None


#: box shells (mesh and node sets, no matrices) by the canonical text of what builds them: a sweep
#: or a benchmark builds the same components many times in one process
_SHELLS: dict = {}


def _box_shell(cname: str, spec: BoxComponent, material) -> FEComponent:
    key = canonical_json({"name": cname, "spec": spec.model_dump(), "material": material.model_dump()})
    shell = _SHELLS.get(key)
    if shell is None:
        if len(_SHELLS) >= 64:
            _SHELLS.clear()
        shell = _SHELLS[key] = box_component(cname, spec, material, matrices=False)
    return shell


def reduced_component(cname: str, sc: Scenario, cache_dir=None, keep_shapes: bool = False,
                      stats: dict | None = None) -> ReducedComponent:
    """Component ``cname`` in reduced coordinates: an FE model through the Craig-Bampton
    reduction (and its cache), a delivered Craig-Bampton model as given, a rigid one."""
    spec = sc.components[cname]
    if isinstance(spec, RigidComponent):
        return reduce_rigid(rigid_component(cname, spec))
    if isinstance(spec, CraigBamptonComponent):
        from .fe_import import read_matrix
        where = f"components.{cname}"
        M = read_matrix(spec.mass, f"{where}.mass").toarray()
        K = read_matrix(spec.stiffness, f"{where}.stiffness").toarray()
        out = None
        if spec.output is not None:
            out = read_matrix(spec.output, f"{where}.output", square=False).toarray()
        return delivered_component(
            cname, M, K, tuple(spec.interfaces), [p.point for p in spec.interfaces.values()],
            tuple(spec.sensors), [p.point for p in spec.sensors.values()], out, spec.coordinates,
            spec.fixed_interface_modes, where)
    if isinstance(spec, BoxComponent):     # the key from the mesh alone; assembled on a miss only
        mat = sc.materials[spec.material]
        return reduce_cached(_box_shell(cname, spec, mat), cache_dir, keep_shapes, stats,
                             build=lambda: box_component(cname, spec, mat))
    return reduce_cached(fe_component(cname, sc), cache_dir, keep_shapes, stats)


def build_system(sc: Scenario, cache_dir: Path | None | bool = None, keep_shapes: bool = False,
                 progress=None) -> System:
    """Build and reduce every component used by a body (each once), lay out the tree."""
    t0 = time.perf_counter()
    stats: dict = {}
    reduced: dict[str, ReducedComponent] = {}
    used = [b.component for b in sc.bodies]
    for cname in dict.fromkeys(used):
        reduced[cname] = reduced_component(cname, sc, cache_dir, keep_shapes, stats)
        if progress:
            progress(cname)
    comps = tuple(reduced[b.component] for b in sc.bodies)

    hinge_of = [-1] * len(sc.bodies)
    hinges = []
    free_axes = []
    # hinges in tree order (BFS from the root) so that free axes are numbered parent-first
    children: dict[int, list[int]] = {}
    hinge_by_q: dict[int, int] = {}
    for i, h in enumerate(sc.hinges):
        pb = sc.body_index(h.inboard.split(".")[0])
        qb = sc.body_index(h.outboard.split(".")[0])
        children.setdefault(pb, []).append(qb)
        hinge_by_q[qb] = i
    order = [0]
    k = 0
    while k < len(order):
        order.extend(children.get(order[k], []))
        k += 1
    hinge_order = [hinge_by_q[b] for b in order[1:]]
    tmp: dict[int, HingeData] = {}
    for i in hinge_order:
        h = sc.hinges[i]
        pname, pif = h.inboard.split(".")
        qname, qif = h.outboard.split(".")
        pb, qb = sc.body_index(pname), sc.body_index(qname)
        hinge_of[qb] = i
        free = np.array(h.free, dtype=bool)
        fidx = np.full(3, -1)
        for a in range(3):
            if free[a]:
                fidx[a] = len(free_axes)
                free_axes.append((i, a))
        tmp[i] = HingeData(
            h.name, pb, qb, comps[pb].interface_index(pif), comps[qb].interface_index(qif),
            quat_to_matrix(h.p_triad), quat_to_matrix(h.q_triad), h.sequence, sequence_axes(h.sequence),
            free, np.array(h.angles, float), np.array(h.rates, float), np.array(h.stiffness, float),
            np.array(h.damping, float), fidx)
    # analog servos (gimbal_pd with sampled = false) act like a spring and a damper about a
    # moving set point: their gains belong to the hinge's stiffness and damping
    for c in sc.controllers:
        if c.kind == "gimbal_pd" and not c.sampled:
            i = next(k for k, h in enumerate(sc.hinges) if h.name == c.hinge)
            hd = tmp[i]
            k, d = hd.stiffness.copy(), hd.damping.copy()
            k[c.axis - 1] += c.kp
            d[c.axis - 1] += c.kd
            tmp[i] = dataclasses.replace(hd, stiffness=k, damping=d)
    hinges = tuple(tmp[i] for i in range(len(sc.hinges)))
    ref_if = tuple(0 if hinge_of[b] < 0 else hinges[hinge_of[b]].inboard for b in range(len(sc.bodies)))
    stats["setup_build_s"] = time.perf_counter() - t0
    return System(sc, comps, tuple(order), tuple(hinge_of), hinges, tuple(free_axes), ref_if, stats)
