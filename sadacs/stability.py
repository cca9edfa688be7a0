"""Does truncation hide an instability of the sampled closed loop? (a check before a run)

The fast solver integrates only the retained modes; a sampled controller (``gimbal_pd``,
``attitude_pd``, at ``solver.step`` with a zero-order hold) can destabilise modes above the
cutoff (near or beyond the control Nyquist frequency) that the truncated model does not have,
so the truncated run looks smooth while the structure would not be. The check: the loop
linearised at the initial configuration (:func:`sadacs.linear.linearize`, outputs = what the
controllers sense, inputs = what they drive), closed as the time loop closes it, for the
retained modes and for every system mode, and the spectral radius of each compared.

Closed loop at the samples: the plant ``x' = A x + B u``, ``y = C x + D u`` held over the step
(ZOH: ``Phi = exp(A h)``, ``Gamma = int_0^h exp(A s) ds B``), the controllers ``u_k = -G y_k``
with ``y_k = C x_k + D u_{k-1}`` (the time loop's feedthrough of the residual uses the held
input), so the state ``[x_k; u_{k-1}]`` evolves by

    [x_{k+1}]   [Phi - Gamma G C   -Gamma G D] [x_k    ]
    [u_k    ] = [   -G C              -G D   ] [u_{k-1}]

and the loop is stable when every eigenvalue lies in the unit disc. Free rigid motions the
controllers do not hold give eigenvalues at 1 (double, from the double poles at 0), so the
test is ``rho <= 1 + RHO_TOL``. The gains are those of the set point at t = 0 (the PD laws are
linear in the error; commands are inputs and do not enter the loop).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

#: spectral radius above which the sampled loop grows (the free motions sit at 1 to rounding)
RHO_TOL = 1e-6


@dataclass(frozen=True)
class LoopStability:
    """modes : flexible modes in the model; rho : spectral radius of the sampled closed loop;
    growth_hz : frequency (Hz) of the eigenvalue of largest modulus (``|log z| / (2 pi h)``);
    time_constant_s : its e-folding time (``h / log rho``, inf when stable)."""
    modes: int
    rho: float
    growth_hz: float
    time_constant_s: float

    @property
    def stable(self) -> bool:
        return self.rho <= 1.0 + RHO_TOL


@dataclass(frozen=True)
class StabilityCheck:
    step: float
    retained: LoopStability
    complete: LoopStability

    @property
    def hidden(self) -> bool:
        """The truncated loop is stable, the complete one is not."""
        return self.retained.stable and not self.complete.stable

    def message(self) -> str:
        r, c = self.retained, self.complete
        if self.hidden:
            return (f"truncation hides an instability: the sampled loop at step {self.step:g} s is stable "
                    f"with the {r.modes} retained modes (spectral radius {r.rho:.6f}) but not with all "
                    f"{c.modes} system modes (radius {c.rho:.6f}: a {c.growth_hz:.4g} Hz oscillation "
                    f"growing e-fold every {c.time_constant_s:.3g} s); the structure would diverge where "
                    f"this run looks smooth. Lower the gains, shorten solver.step (control Nyquist "
                    f"{0.5 / self.step:.4g} Hz) or filter the sensed motion")
        if not r.stable:
            return (f"the sampled loop at step {self.step:g} s is unstable with the retained modes (spectral "
                    f"radius {r.rho:.6f}, {r.growth_hz:.4g} Hz, e-fold every {r.time_constant_s:.3g} s)")
        return (f"the sampled loop at step {self.step:g} s is stable with the {r.modes} retained modes "
                f"(radius {r.rho:.6f}) and with all {c.modes} system modes (radius {c.rho:.6f})")

    def to_dict(self) -> dict:
        out = {"step": self.step, "hidden_instability": self.hidden}
        for k, v in (("retained", self.retained), ("complete", self.complete)):
            out[k] = {"modes": v.modes, "rho": v.rho, "stable": v.stable, "growth_hz": v.growth_hz,
                      "time_constant_s": v.time_constant_s}
        return out


def sensed_channels(sc) -> list[str]:
    """The channels the sampled controllers sense (hinge angle and rate; root attitude and rate)."""
    out = []
    root = sc.bodies[0].name
    for c in sc.controllers:
        if c.kind == "gimbal_pd" and c.sampled:
            out += [f"hinge.{c.hinge}.angle{c.axis}", f"hinge.{c.hinge}.rate{c.axis}"]
        elif c.kind == "attitude_pd":
            out += [f"body.{root}.attitude", f"body.{root}.rate"]
    return list(dict.fromkeys(out))


def _gain_matrix(sc, system, lm) -> np.ndarray:
    """G (n_in, n_out): u = -G y for the sampled controllers, in the linear model's names."""
    from .rotations import quat_to_matrix
    G = np.zeros((len(lm.inputs), len(lm.outputs)))
    ins = {n: i for i, n in enumerate(lm.inputs)}
    outs = {n: i for i, n in enumerate(lm.outputs)}
    root = sc.bodies[0]
    R0 = quat_to_matrix(root.orientation or [1.0, 0.0, 0.0, 0.0])
    for c in sc.controllers:
        if c.kind == "gimbal_pd" and c.sampled:
            j = ins[f"hinge.{c.hinge}.torque{c.axis}"]
            G[j, outs[f"hinge.{c.hinge}.angle{c.axis}"]] += c.kp
            G[j, outs[f"hinge.{c.hinge}.rate{c.axis}"]] += c.kd
        elif c.kind == "attitude_pd":
            # torque (root frame) = -kp log(R_c^T R) - kd w; to first order log(R_c^T R) varies as
            # R0^T dtheta (dtheta: the attitude output, N frame)
            for a, ax in enumerate("xyz"):
                j = ins[f"body.{root.name}.torque.{ax}"]
                for b, bx in enumerate("xyz"):
                    G[j, outs[f"body.{root.name}.attitude.{bx}"]] += c.kp * R0[b, a]
                G[j, outs[f"body.{root.name}.rate.{ax}"]] += c.kd
    return G


def _sampled_radius(lm, G, h: float) -> LoopStability:
    A, B, C, D = lm.A, lm.B, lm.C, lm.D
    n, m = A.shape[0], B.shape[1]
    E = sla.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * h)
    Phi, Gam = E[:n, :n], E[:n, n:]
    top = np.hstack([Phi - Gam @ G @ C, -Gam @ G @ D])
    bottom = np.hstack([-G @ C, -G @ D])
    z = np.linalg.eigvals(np.vstack([top, bottom]))
    k = int(np.argmax(np.abs(z)))
    rho = float(np.abs(z[k]))
    growth_hz = float(abs(np.angle(z[k])) / (2 * np.pi * h))
    tc = h / np.log(rho) if rho > 1.0 + RHO_TOL else np.inf
    return LoopStability(int(getattr(lm, "n_flexible", 0)), rho, growth_hz, float(tc))


def check_sampled_loop(sc, system=None, cache_dir=None) -> StabilityCheck | None:
    """:class:`StabilityCheck` of the scenario's sampled loops (None without sampled
    controllers or without flexible bodies: there is nothing truncation could hide)."""
    from .linear import linearize
    from .scenario import Outputs
    from .simulate import Simulator
    chans = sensed_channels(sc)
    if not chans:
        return None
    sc2 = sc.model_copy(update={"outputs": Outputs(channels=chans)})
    sim_r = Simulator(sc2, cache_dir, system=system)
    if sim_r.fb is None:
        return None
    results = []
    for sim in (sim_r, Simulator(sc2, cache_dir, system=sim_r.system, retained=10**9)):
        lm = linearize(sim)
        st = _sampled_radius(lm, _gain_matrix(sc2, sim.system, lm), float(sc.solver.step))
        results.append(LoopStability(int(sim.fb.r), st.rho, st.growth_hz, st.time_constant_s))
    return StabilityCheck(float(sc.solver.step), results[0], results[1])
