"""Geometrically exact truth for the Kane-Ryan-Banerjee spin-up beam (REFERENCES.md).

A planar cantilever (length ``L``, bending stiffness ``EI``, mass per length ``rhoA``, axial
stiffness ``EA``) whose root is a clamp turned about z by the prescribed angle

    theta(t) = (W/T) [t^2/2 + (T/(2 pi))^2 (cos(2 pi t/T) - 1)]   for t < T,   W (t - T/2) after,

modelled in Exudyn with large-deformation 2D beam elements, so that geometric stiffening and
centrifugal softening are both in the model (the effects the SADACS method and a constant-
stiffness floating-frame model leave out).

Elements (``element``)
    * ``"gebeam"``: ``ObjectBeamGeometricallyExact2D`` (Simo-Reissner beam on ``NodeRigidBody2D``
      nodes: x, y, rotation). The benchmark is an Euler-Bernoulli beam, so the shear stiffness is
      made that of a solid section, ``GA = kappa G A`` with ``G = E / (2 (1 + nu))``,
      ``nu = 0.3``, ``kappa = 5/6``, i.e. ``GA = EA / 3.12`` (8.97e6 N for KRB: shear
      flexibility ``EI / (GA L^2) = 1.6e-5``; GA = 1e9 N moves the W = 6 minimum by 7e-6
      relative). Rotary inertia ``rhoA * I/A`` with the KRB ``I/A = 5e-4 m^2`` (setting it to
      ~0 moves the minimum by 2e-5 relative).
    * ``"ancf"``: ``ObjectANCFCable2D`` (Euler-Bernoulli ANCF cable on ``NodePoint2DSlope1``
      nodes: x, y and the slope vector dr/dx), no shear, no rotary inertia.

Prescribed root motion (kinematic, exact up to the Newton tolerance)
    A *hub node* (``NodeRigidBody2D``) has its three coordinates x, y, phi tied to a ground
    coordinate by ``CoordinateConstraint`` objects (index-3 algebraic equations): x = 0, y = 0,
    and phi = theta(t) through the constraint's ``offsetUserFunction`` (a Python function of t).
    * gebeam: the hub node *is* the beam's first node (the clamp is its coordinates themselves).
    * ancf: the hub is a separate ``ObjectRigidBody2D`` (1 kg, 1 kg m^2: its motion is fully
      prescribed, so its inertia only changes the constraint reactions) clamped to the root of
      the first cable element by an ``ObjectJointGeneric`` constraining x, y and the rotation
      about z between ``MarkerNodeRigid`` (hub) and ``MarkerBodyRigid`` (element 0 at local
      x = 0, whose rotation is the direction of the root slope vector).

Integration: generalised-alpha (Exudyn default spectral radius 0.9), fixed step ``step``,
Newton ``relativeTolerance = absoluteTolerance = 1e-6`` (Exudyn's defaults fail to converge at
t = 0.05 s, DESIGN.md section 4). Measured at W = 6, 20 elements: the minimum tip deflection
changes by 2e-5 relative from h = 2e-3 to h = 1e-3 and by 7e-4 from 10 to 20 elements.

Outputs (one row per output time ``k * output_step``, k = 0..round(duration / output_step))
    ``sensor.beam.tip.disp.{x,y,z}``: tip displacement relative to the rotating root frame, in
    that frame: ``R(phi)^T (r_tip - r_root) - [L, 0]``, with phi the simulated root rotation
    (y: transverse deflection, x: axial shortening (< 0) or centrifugal stretch (> 0), z = 0).
    ``hinge.hub.angle3``: the simulated root rotation, equal to the prescribed theta(t) to the
    Newton tolerance (checked in the tests to 1e-8 rad).
    Exudyn sensors record every integration step; the output grid is sampled from them by linear
    interpolation (exact when ``output_step`` is a multiple of ``step``).

Cache: ``.npz`` files (``allow_pickle=False``) under ``$SADACS_CACHE_DIR/beam_truth/``
(default ``~/.cache/sadacs/beam_truth/``; ``cache_dir``: a root path, or False for none), keyed by
the sha256 of a canonical JSON of every argument (EA and output_step resolved to numbers) and
:func:`code_version` (``MODEL_VERSION``, a hash of this module's source, Exudyn's version). Each
entry stores that key (digest, text, version) and is used only when it equals the requested one;
otherwise it is recomputed and overwritten. Written to a temporary file unique to the writer and
renamed (atomic); an unreadable entry is deleted and recomputed.
"""
from __future__ import annotations

import functools
import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from sadacs.craig_bampton import (atomic_savez, canonical_json, key_arrays, key_digest, safe_name,
                                  source_digest, stored_key)

MODEL_VERSION = "beam_truth-1"
KRB_EA = 7.0e10 * 4.0e-4          # E A of the Kane-Ryan-Banerjee beam, N
KRB_I_OVER_A = 2.0e-7 / 4.0e-4    # I / A of the KRB section, m^2 (rotary inertia rhoA * I/A)
SHEAR_FACTOR = 5.0 / 6.0 / (2.0 * (1.0 + 0.3))   # GA / EA for the gebeam element
NEWTON_TOL = 1e-6

COLUMNS = ["t", "sensor.beam.tip.disp.x", "sensor.beam.tip.disp.y", "sensor.beam.tip.disp.z",
           "hinge.hub.angle3"]
ELEMENTS = ("gebeam", "ancf")


def spin_up_angle(t, W, T):
    """Prescribed root angle theta(t) (scalar or array)."""
    t = np.asarray(t, dtype=float)
    c = T / (2.0 * np.pi)
    return np.where(t < T, W / T * (0.5 * t * t + c * c * (np.cos(t / c) - 1.0)), W * (t - 0.5 * T))


def _cache_dir(cache_dir) -> Path | None:
    from .result_cache import cache_root
    return cache_root(cache_dir, "beam_truth")


@functools.lru_cache(maxsize=None)
def code_version() -> str:
    """This module's model version, a hash of its source and Exudyn's version (once per process)."""
    import exudyn
    return f"{MODEL_VERSION};src={source_digest(('reference.beam_truth',))[:24]};exudyn={exudyn.__version__}"


source_digest(("reference.beam_truth",))     # at import: the version of the code this process runs


def _key_text(args: dict, version: str | None = None) -> str:
    return canonical_json({"cache": "beam_truth", "args": args,
                           "version": code_version() if version is None else version})


def _key(args: dict) -> str:
    return key_digest(_key_text(args))


def _entry_path(root: Path, args: dict, key: str) -> Path:
    tag = safe_name(f"{args['element']}-W{args['W']:g}-n{args['n_elements']}")
    return root / f"{tag}-{key[:32]}.npz"


def _load(path: Path, key: str, key_text: str, version: str):
    """(data, meta), or None if absent, made from another key (left to be overwritten) or
    unreadable/inconsistent (then deleted)."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if stored_key(z) != (key, key_text, version):
                return None
            cols = [str(c) for c in z["columns"]]
            data = z["data"].copy()
            meta = json.loads(str(z["meta"]))
        if cols != COLUMNS or data.ndim != 2 or data.shape[1] != len(COLUMNS):
            raise ValueError("columns")
        return data, meta
    except Exception:      # a corrupt entry is recomputed, never trusted
        path.unlink(missing_ok=True)
        return None


def _save(path: Path, data: np.ndarray, meta: dict, key: str, key_text: str, version: str) -> None:
    arrays = dict(data=np.asarray(data, float), columns=np.array(COLUMNS, dtype=str),
                  meta=np.array(json.dumps(meta)))
    arrays.update(key_arrays(key, key_text, version))
    atomic_savez(path, arrays)


def _simulate(W, T, L, EI, rhoA, EA, n_elements, step, duration, element):
    """Run Exudyn; returns (t, r_tip (n, 2), phi_root (n,), info) at every integration step."""
    import exudyn as exu
    from exudyn.itemInterface import (CoordinateConstraint, MarkerBodyRigid, MarkerNodeCoordinate,
                                      MarkerNodeRigid, NodePoint2DSlope1, NodePointGround,
                                      NodeRigidBody2D, ObjectANCFCable2D,
                                      ObjectBeamGeometricallyExact2D, ObjectJointGeneric,
                                      ObjectRigidBody2D, SensorNode)

    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    le = L / n_elements
    if element == "gebeam":
        nodes = [mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[i * le, 0.0, 0.0]))
                 for i in range(n_elements + 1)]
        for i in range(n_elements):
            mbs.AddObject(ObjectBeamGeometricallyExact2D(
                nodeNumbers=[nodes[i], nodes[i + 1]], length=le, massPerLength=rhoA,
                crossSectionInertia=rhoA * KRB_I_OVER_A, bendingStiffness=EI, axialStiffness=EA,
                shearStiffness=SHEAR_FACTOR * EA))
        hub = nodes[0]                       # the clamp is the first node's coordinates
    else:
        nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[i * le, 0.0, 1.0, 0.0]))
                 for i in range(n_elements + 1)]
        elems = [mbs.AddObject(ObjectANCFCable2D(
            nodeNumbers=[nodes[i], nodes[i + 1]], length=le, massPerLength=rhoA,
            bendingStiffness=EI, axialStiffness=EA)) for i in range(n_elements)]
        hub = mbs.AddNode(NodeRigidBody2D(referenceCoordinates=[0.0, 0.0, 0.0]))
        mbs.AddObject(ObjectRigidBody2D(nodeNumber=hub, mass=1.0, inertia=1.0))
        m_hub = mbs.AddMarker(MarkerNodeRigid(nodeNumber=hub))
        m_root = mbs.AddMarker(MarkerBodyRigid(bodyNumber=elems[0], localPosition=[0.0, 0.0, 0.0]))
        mbs.AddObject(ObjectJointGeneric(markerNumbers=[m_hub, m_root], constrainedAxes=[1, 1, 0, 0, 0, 1]))

    c = T / (2.0 * math.pi)
    a = W / T

    def theta(mbs_, t, item, offset):     # offsetUserFunction of the rotation constraint
        return a * (0.5 * t * t + c * c * (math.cos(t / c) - 1.0)) if t < T else W * (t - 0.5 * T)

    ground = mbs.AddNode(NodePointGround())
    m_ground = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
    for k in range(3):                    # hub x = 0, y = 0, phi = theta(t)
        mk = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=hub, coordinate=k))
        mbs.AddObject(CoordinateConstraint(markerNumbers=[m_ground, mk],
                                           offsetUserFunction=theta if k == 2 else 0))
    s_tip = mbs.AddSensor(SensorNode(nodeNumber=nodes[-1], storeInternal=True, writeToFile=False,
                                     outputVariableType=exu.OutputVariableType.Position))
    s_hub = mbs.AddSensor(SensorNode(nodeNumber=hub, storeInternal=True, writeToFile=False,
                                     outputVariableType=exu.OutputVariableType.Rotation))
    mbs.Assemble()

    n_steps = int(math.ceil(duration / step - 1e-9))
    ss = exu.SimulationSettings()
    ss.timeIntegration.numberOfSteps = n_steps
    ss.timeIntegration.endTime = n_steps * step
    ss.timeIntegration.newton.relativeTolerance = NEWTON_TOL
    ss.timeIntegration.newton.absoluteTolerance = NEWTON_TOL
    ss.timeIntegration.verboseMode = 0
    ss.solution.file.write = False
    ss.solution.sensors.writePeriod = step
    t0 = time.perf_counter()
    try:
        ok = mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha)
    except Exception as e:   # Exudyn raises on Newton failure in some configurations
        raise RuntimeError(f"beam truth ({element}, W = {W}): Exudyn failed: {e}") from None
    wall = time.perf_counter() - t0
    if ok is False:
        raise RuntimeError(f"beam truth ({element}, W = {W}): Exudyn's solver did not converge")
    tip = np.asarray(mbs.GetSensorStoredData(s_tip))
    rot = np.asarray(mbs.GetSensorStoredData(s_hub))
    it = mbs.sys["dynamicSolver"].it
    info = {"wall_time": wall, "n_steps": n_steps,
            "newton_iterations": int(getattr(it, "newtonStepsCount", -1))}
    return tip[:, 0], tip[:, 1:3], rot[:, 3], info


def run_spin_up_truth(W=6.0, T=15.0, L=10.0, EI=14000.0, rhoA=1.2, EA=None, n_elements=20,
                      step=2e-3, duration=20.0, element="gebeam", output_step=None, *,
                      cache_dir=None) -> pd.DataFrame:
    """Tip displacement of the spin-up beam in the rotating root frame (see the module doc).

    ``EA=None``: the KRB value 7e10 * 4e-4 = 2.8e7 N. ``output_step=None``: ``step``.
    ``cache_dir``: None = ``$SADACS_CACHE_DIR`` (default ``~/.cache/sadacs``), a path, or False
    (no caching). ``df.attrs`` holds ``wall_time`` (s, of the Exudyn run), ``n_steps``,
    ``newton_iterations``, ``from_cache`` and ``key``."""
    if element not in ELEMENTS:
        raise ValueError(f"element must be one of {ELEMENTS}, not {element!r}")
    EA = KRB_EA if EA is None else EA
    output_step = step if output_step is None else output_step
    args = {"W": float(W), "T": float(T), "L": float(L), "EI": float(EI), "rhoA": float(rhoA),
            "EA": float(EA), "n_elements": int(n_elements), "step": float(step),
            "duration": float(duration), "element": element, "output_step": float(output_step)}
    if n_elements < 1 or min(T, L, EI, rhoA, EA, step, duration, output_step) <= 0:
        raise ValueError(f"invalid beam truth arguments: {args}")
    version = code_version()
    key_text = _key_text(args, version)
    key = key_digest(key_text)
    root = _cache_dir(cache_dir)
    path = None if root is None else _entry_path(root, args, key)
    hit = None if path is None else _load(path, key, key_text, version)
    if hit is not None:
        data, meta = hit
        meta["from_cache"] = True
    else:
        t, r, phi, meta = _simulate(args["W"], args["T"], args["L"], args["EI"], args["rhoA"],
                                    args["EA"], args["n_elements"], args["step"],
                                    args["duration"], element)
        cs, sn = np.cos(phi), np.sin(phi)
        dx = cs * r[:, 0] + sn * r[:, 1] - L         # R(phi)^T r_tip - [L, 0]; the root is at 0
        dy = -sn * r[:, 0] + cs * r[:, 1]
        n_out = int(round(duration / output_step))
        to = output_step * np.arange(n_out + 1)
        if to[-1] > t[-1] + 1e-9 * step:
            raise ValueError(f"output time {to[-1]} beyond the simulated {t[-1]}")
        data = np.column_stack([to, np.interp(to, t, dx), np.interp(to, t, dy), np.zeros_like(to),
                                np.interp(to, t, phi)])
        meta["key"] = key
        if path is not None:
            try:
                _save(path, data, meta, key, key_text, version)
            except OSError:
                pass
        meta["from_cache"] = False
    df = pd.DataFrame(data, columns=COLUMNS)
    df.attrs.update(meta)
    return df


def spin_up_truth_for(scenario, *, element="gebeam", n_elements=20, step=2e-3,
                      cache_dir=None) -> pd.DataFrame:
    """The truth for a loaded spin-up-beam :class:`sadacs.scenario.Scenario` (any variant):
    W and T from its ``spin_up`` gimbal command (``rate``, ``duration``; ``start`` must be 0),
    the run length from ``solver.duration``, sampled at its output times ``k * solver.step``.
    The beam is the KRB beam (the defaults of :func:`run_spin_up_truth`; the scenario's box
    section is tuned to the same EI and rho A), integrated at ``step``."""
    cmds = [c.command for c in scenario.controllers
            if c.kind == "gimbal_pd" and c.command.kind == "spin_up"]
    if len(cmds) != 1:
        raise ValueError(f"{scenario.name}: expected one spin_up gimbal command, found {len(cmds)}")
    cmd = cmds[0]
    if cmd.start != 0.0:
        raise ValueError(f"{scenario.name}: spin_up command start = {cmd.start}, only 0 is supported")
    return run_spin_up_truth(W=cmd.rate, T=cmd.duration, n_elements=n_elements, step=step,
                             duration=scenario.solver.duration, element=element,
                             output_step=scenario.solver.step, cache_dir=cache_dir)
