"""Settings, results and the Exudyn import of the Exudyn reference (the bottom of its imports).

:class:`ReferenceSettings` (integrator, Newton, modes, damping, rings) and its default
``DEFAULT_SETTINGS``, the result of a run :class:`ReferenceRun`, the failure
:class:`ReferenceFailed` (with the partial table), ``CODE_VERSION`` (part of the result cache's
key), and the import of Exudyn (``exudynCPPfast`` when available, :func:`exudyn_module_name`).
Imported by ``reference.exudyn_scene``, ``exudyn_probe``, ``exudyn_integrate`` and
``exudyn_run``; imports none of them.
"""
from __future__ import annotations

import contextlib
import io
import math
import os
import sys
from dataclasses import asdict, dataclass, field

from sadacs.results import SimulationResult

CODE_VERSION = "exudyn-run-2"   # bump when the results of a run change


@dataclass(frozen=True)
class ReferenceSettings:
    """Integrator settings of the reference.

    spectral_radius : generalised-alpha rho_inf (1: no numerical damping; < 1 damps the highest
        frequencies, which the component modes do not resolve at large steps anyway).
    modified_newton : reuse the Jacobian across iterations and steps (Exudyn updates it when the
        contraction is poor); ``False``: full Newton, one Jacobian per iteration.
    relative_tolerance, absolute_tolerance : Newton tolerances.
    max_iterations : Newton iterations per step before Exudyn gives up.
    linear_solver : "EXUdense" or "EigenSparse".
    n_modes : fixed-interface modes per component (None: each component's own count).
    modal_damping : damping ratio of every mode of each flexible body clamped at its reference
        interface (None: the scenario's ``solver.modal_damping``). The fast solver gives that
        ratio to every *system* mode; a per-body damping matrix cannot do exactly that (system
        modes mix bodies and change with the gimbal angles), so a system mode's ratio in the
        reference is a participation-weighted mix of its bodies' ratios (equal to zeta when all
        bodies' modes get zeta and the system mode is close to one body's clamped mode).
    ring_mass, ring_inertia : of the ring bodies of 2-3 axis hinges.
    zoh_restart : also restart the integrator at every sample when controllers act (then the
        held torque also enters the acceleration at t_k: exact ZOH, second order). Off by
        default: Exudyn's restart (accelerations from its initial-condition solve) done 1000
        times injects a spurious motion; on closed-loop-slew made rigid (E x 1e4) it grew out of
        the slew plane to 1.5e-5 rad/s in 10 s at h = solver.step / 4 (falling like h^2.7),
        where the motion must stay planar (Pinocchio: 0). Without it the error is the O(h) ZOH
        lag (``reference.exudyn_integrate``, "Time"): 2.9e-7 rad there, halving with h.
    """
    spectral_radius: float = 0.9
    modified_newton: bool = True
    relative_tolerance: float = 1e-8
    absolute_tolerance: float = 1e-10
    max_iterations: int = 25
    linear_solver: str = "EXUdense"
    n_modes: int | None = None
    modal_damping: float | None = None
    ring_mass: float = 1e-4
    ring_inertia: float = 1e-8
    zoh_restart: bool = False

    def version(self) -> str:
        return ";".join(f"{k}={v}" for k, v in sorted(asdict(self).items()))


DEFAULT_SETTINGS = ReferenceSettings()


def substeps(sample_step: float, step: float) -> int:
    """Integration steps per sample interval for a requested ``step``: the reference runs at
    ``sample_step / substeps`` (a whole number per sample, at most the step asked)."""
    return max(1, int(math.ceil(sample_step / float(step) - 1e-9)))


class ReferenceFailed(RuntimeError):
    """The reference could not integrate the scene (Newton failed, non-finite state). ``partial``:
    the output table up to the last sample it reached (a ``SimulationResult``), for diagnosis."""

    def __init__(self, message: str, partial=None):
        super().__init__(message)
        self.partial = partial


@dataclass
class ReferenceRun:
    """result : the output table (``SimulationResult``); step : integration step used (s);
    wall_s : wall time of build + integration (s) of this run (for ``step="auto"``: of the
    converged run; the whole refinement is in ``counters["auto"]``); counters : steps,
    newton_iterations, jacobians, solves, wall_s, build_s, integrate_s, ode2, ae, cached..."""
    result: SimulationResult
    step: float
    wall_s: float
    counters: dict = field(default_factory=dict)


def _exudyn():
    """Exudyn, preferably its ``exudynCPPfast`` module (the same code without range checks, same
    results; up to ~1.9x faster on the 87-89 coordinate scenes, no gain on the small ones:
    ``reports/bench_reference.md``). The choice is made at the first import of exudyn in the
    process, so it only applies when nothing imported exudyn before; ``SADACS_EXUDYN_FAST=0`` (or
    an explicit ``sys.exudynFast``) opts out. Exudyn announces the fast module on stdout:
    silenced."""
    if "exudyn" not in sys.modules and not hasattr(sys, "exudynFast") \
            and os.environ.get("SADACS_EXUDYN_FAST", "1").strip() != "0":
        sys.exudynFast = True
        with contextlib.redirect_stdout(io.StringIO()):
            import exudyn  # noqa: F401
    import exudyn
    return exudyn


def exudyn_module_name() -> str:
    """"exudynCPPfast" or "exudynCPP": the compiled module the reference runs on."""
    return str(getattr(_exudyn(), "_compiledModuleName", "exudynCPP"))
