"""The rigid tree of a scenario run through Pinocchio: ``sadacs reference FILE --rigid``.

An independent rigid run (the paper's MBDY role played by Pinocchio's articulated-body
algorithm) with the same loads and controllers as the fast solver (shared definitions:
``sadacs.loads``, the scene's input tables and controller laws), no flexibility: flexible
channels (sensor ``disp``, flexible gimbal angles) are zero. Kinematic channels come from
Pinocchio's frame placements and velocities, not from sadacs' own kinematics.

Integration: classical RK4 on (q, v) with Pinocchio's ``integrate`` for the configuration,
``substeps`` steps per sample, split at the load-profile breakpoints. Summing stage twists makes the free-flyer attitude 2nd order
(sadacs' Munthe-Kaas integrator is 4th), so substeps are kept small for a cross-check.
"""
from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from sadacs.rotations import log_so3, matrix_to_quat
from sadacs.scenario import Scenario
from sadacs.results import SimulationResult
from sadacs.scene import Scene, stage_times

from .pinocchio_model import (body_poses, build_pinocchio_model, fext_to_pin, q_from_pin, q_to_pin,
                              v_from_pin, v_to_pin)


def run_rigid(sc: Scenario, substeps: int = 8, cache_dir=None) -> SimulationResult:
    t0 = time.perf_counter()
    sim = Scene(sc, cache_dir)
    model, data, maps = build_pinocchio_model(sim.tree)
    h = sc.solver.step
    N = int(round(sc.solver.duration / h))
    times = h * np.arange(N + 1)
    nf, ir, nv = sim.n_free, sim.i_root, sim.packed.nv
    K, D = sim.k_axis, sim.c_axis
    zeros_y = np.zeros(sim.n_out)

    def loads(u):
        tau = np.zeros(nv)
        tau[6:] = u[:nf]
        tau[:6] = u[ir:ir + 6]
        fext = np.zeros((sim.packed.nb, 6))
        sim.body_wrenches(u, fext)
        return tau, fext_to_pin(model, maps, fext) if sim.wrench_pairs else None

    def accel(qp, vp, u):
        tau, fx = loads(u)
        q = q_from_pin(maps, qp)
        v = v_from_pin(maps, vp)
        tau[6:] += -K * q[7:] - D * v[6:]
        tp = v_to_pin(maps, tau)
        a = pin.aba(model, data, qp, vp, tp) if fx is None else pin.aba(model, data, qp, vp, tp, fx)
        return np.array(a)

    qp = q_to_pin(maps, sim.q0)
    vp = v_to_pin(maps, sim.v0)
    out = np.empty((N + 1, len(sim.columns)))
    U3 = cmds = None
    k0 = 0
    seg_ends = sim.segment_ends(times)      # steps split at the load-profile breakpoints
    has_ctrl = sim.has_sampled_control
    for k in range(N + 1):
        if k < N and (U3 is None or k >= k0 + len(U3)):
            k0 = k
            U3, cmds = sim.tabulate(k, min(N, k + 2048), times, 1)
        q = q_from_pin(maps, qp)
        v = v_from_pin(maps, vp)
        _record_pin(sim, model, data, maps, out[k], qp, q, v)
        if k == N:
            break
        u_ctrl = sim.control_from_state(k - k0, cmds, q, v, zeros_y, zeros_y) if has_ctrl else np.zeros(sim.n_in)
        edges = [times[k]] + seg_ends[k] + [times[k + 1]]
        sub = [(a + j * (b - a) / substeps, (b - a) / substeps) for a, b in zip(edges[:-1], edges[1:])
               for j in range(substeps)]
        for ta, hs in sub:
            U = sim.u_open(stage_times(ta, hs, sim.opts.step)) + u_ctrl
            k1v = vp
            k1a = accel(qp, vp, U[0])
            q2 = pin.integrate(model, qp, 0.5 * hs * k1v)
            k2v = vp + 0.5 * hs * k1a
            k2a = accel(q2, k2v, U[1])
            q3 = pin.integrate(model, qp, 0.5 * hs * k2v)
            k3v = vp + 0.5 * hs * k2a
            k3a = accel(q3, k3v, U[1])
            q4 = pin.integrate(model, qp, hs * k3v)
            k4v = vp + hs * k3a
            k4a = accel(q4, k4v, U[2])
            qp = pin.integrate(model, qp, hs / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v))
            vp = vp + hs / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a)
    wall = time.perf_counter() - t0
    return SimulationResult(times, list(sim.columns), out,
                            {"steps": N * substeps, "wall_s": wall, "backend": "pinocchio"}, [])


def _record_pin(sim, model, data, maps, row, qp, q, v) -> None:
    s = sim.system
    R, r = body_poses(model, data, maps, qp)
    col = 0
    for ch in sim.plant.outputs.channels:
        if ch.kind == "hinge":
            hd = s.hinges[s.hinge_index(ch.owner)]
            a = ch.axis - 1
            i = hd.free_index[a]
            if ch.quantity == "rate":
                row[col] = v[6 + i] if i >= 0 else 0.0
            else:
                row[col] = q[7 + i] if i >= 0 else hd.angles[a]
            col += 1
        elif ch.kind == "body":
            kb = sim.pos[s.body_index(ch.owner)]
            if ch.quantity == "attitude":
                row[col:col + 4] = matrix_to_quat(R[kb])
                col += 4
            else:
                vp = v_to_pin(maps, v)
                pin.forwardKinematics(model, data, qp, vp)
                pin.updateFramePlacements(model, data)
                w = pin.getFrameVelocity(model, data, maps.body_frame[kb], pin.LOCAL).angular
                row[col:col + 3] = np.array(w)
                col += 3
        else:
            b = s.body_index(ch.owner)
            kb = sim.pos[b]
            c = s.comps[b]
            if ch.quantity == "disp":
                row[col:col + 3] = 0.0
            elif ch.quantity == "pos":
                row[col:col + 3] = r[kb] + R[kb] @ c.sensor_points[c.sensor_index(ch.sensor)]
            else:
                row[col:col + 3] = log_so3(R[kb])
            col += 3
