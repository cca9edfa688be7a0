"""sadacs: fast flexible-multibody simulation for spacecraft control design (the SADACS method).

Each body is a Craig-Bampton component; bodies are joined through 3-axis Euler gimbals by a
structural merge; one eigensolution gives the system modes; the retained ones are integrated as
uncoupled oscillators and the truncated ones kept quasi-statically, beside a fully nonlinear
rigid-body tree; modes are recomputed as the gimbal angles change.

The Python API (the command line ``sadacs`` does the same from a scenario file)::

    import sadacs
    sc = sadacs.load("scene.toml")                  # or sadacs.from_dict({...}) from Python objects
    report = sadacs.mode_report(sc)                 # component and system modes, effective masses
    df = sadacs.run(sc)                             # pandas DataFrame: t and one column per channel
    lm = sadacs.linearize(sc)                       # state-space model (lm.to_control() for python-control)

(The names differ from the submodules ``sadacs.modes`` and ``sadacs.simulate``, which hold the
lower-level functions, so that importing those never shadows these.)

Scenarios follow the TOML contract (README, "Scenario format"); components may be boxes,
rigid bodies, Matrix Market matrices, NASTRAN models, solid meshes or delivered Craig-Bampton
models. Importing this package is cheap: the solver modules load on first use.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["load", "from_dict", "build", "mode_report", "run", "linearize", "ModesReport",
           "Scenario", "ScenarioError", "SimulationFailed"]
__version__ = "0.1.0"


def load(path, overrides=(), variant: str | None = None):
    """Read and validate a scenario file (:class:`sadacs.scenario.Scenario`).

    overrides : ``--set``-style assignments, e.g. ``["solver.cutoff_hz=10"]``.
    variant : a shipped ``[variants.NAME]`` of the file (e.g. ``"ci"``).
    Raises :class:`ScenarioError` naming the file, the key and the reason."""
    from .scenario import load_scenario
    return load_scenario(path, list(overrides), variant)


def from_dict(data: dict, base_dir=None):
    """A validated scenario from Python objects: a dict with the keys of the TOML contract.
    File paths of imported components are taken relative to ``base_dir`` (default: the working
    folder)."""
    import copy

    from .scenario import _resolve_paths, parse_scenario
    raw = copy.deepcopy(data)
    _resolve_paths(raw, Path(base_dir) if base_dir is not None else Path.cwd())
    return parse_scenario(raw, source="<python>", clip_modes=False)


def _as_scenario(sc):
    from .scenario import Scenario
    if isinstance(sc, Scenario):
        return sc
    if isinstance(sc, (str, Path)):
        return load(sc)
    if isinstance(sc, dict):
        return from_dict(sc)
    raise TypeError(f"expected a Scenario, a scenario file or a dict, got {type(sc).__name__}")


def build(sc, cache_dir=None, keep_shapes: bool = False):
    """Build and reduce every component, lay out the tree (:class:`sadacs.system.System`).
    cache_dir: the reduction cache (None: ``$SADACS_CACHE_DIR`` or ``~/.cache/sadacs``; False:
    none)."""
    from .system import build_system
    return build_system(_as_scenario(sc), cache_dir, keep_shapes)


@dataclass(frozen=True)
class ModesReport:
    """What :func:`mode_report` found at one configuration.

    system : the system's flexible modes (:class:`sadacs.modes.SystemModes`: ``hz``, ``shapes``,
        ``retained``, ``n_rigid``). components : reduced model per component name.
    effective_mass : per component, the effective masses of its fixed-interface modes about its
        first interface (:class:`sadacs.modes.EffectiveMass`).
    participation : the retained system modes' participation in the free gimbal axes and the
        root motion (:class:`sadacs.modes.SystemParticipation`)."""
    system: object
    components: dict
    effective_mass: dict
    participation: object
    angles: object = field(default=None)

    def table(self):
        """The system's flexible modes as a pandas DataFrame (``hz``, ``retained``)."""
        import pandas as pd
        hz = self.system.hz
        return pd.DataFrame({"mode": range(1, len(hz) + 1), "hz": hz,
                             "retained": [k < self.system.retained for k in range(len(hz))]})

    def component_table(self):
        """One row per component: nodes, mass, centre of mass, first fixed-interface frequency
        and the fraction of its mass (translation) the kept modes carry."""
        import pandas as pd
        rows = []
        for name, c in self.components.items():
            em = self.effective_mass[name]
            rows.append({"component": name, "rigid": c.rigid, "nodes": c.n_nodes, "mass": c.mass,
                         "com_x": c.com[0], "com_y": c.com[1], "com_z": c.com[2],
                         "modes": c.n_fixed, "first_hz": c.fixed_interface_hz[0] if c.n_fixed else float("nan"),
                         **{f"fraction_{d}": em.fraction[i] for i, d in enumerate(("tx", "ty", "tz", "rx", "ry", "rz"))}})
        return pd.DataFrame(rows)


def mode_report(sc, angles=None, cache_dir=None) -> ModesReport:
    """Component and system modes at a configuration (default: the initial gimbal angles),
    as ``sadacs modes`` reports them."""
    from .merge import merge
    from .modes import component_effective_mass, system_modes, system_participation
    sc = _as_scenario(sc)
    system = build(sc, cache_dir)
    angles = system.initial_angles() if angles is None else angles
    merged = merge(system, angles, springs=True)
    m = system_modes(merged, system, cutoff_hz=sc.solver.cutoff_hz, count=sc.solver.retained_modes)
    comps = {b.component: c for b, c in zip(sc.bodies, system.comps)}
    return ModesReport(m, comps, {k: component_effective_mass(c, 0) for k, c in comps.items()
                                  if len(c.interface_points)},                # (a lone rigid body has none)
                       system_participation(merged, system, m), angles)


def run(sc, cache_dir=None, progress=None, **kw):
    """Run the fast solver; returns a pandas DataFrame (``t`` and one column per channel
    component, as the command line writes it) with the run's counters, mode updates and the
    sampled-loop check (:mod:`sadacs.stability`; a RuntimeWarning when truncation hides an
    instability) in ``df.attrs``. Raises :class:`SimulationFailed` (with ``.partial``) if the run left its
    physics."""
    import warnings

    from .simulate import Simulator
    from .stability import check_sampled_loop
    sc = _as_scenario(sc)
    sim = Simulator(sc, cache_dir, **kw)
    check = check_sampled_loop(sc, system=sim.system) if sim.has_sampled_control else None
    if check is not None and (check.hidden or not check.retained.stable):
        warnings.warn(f"{sc.name}: {check.message()}", RuntimeWarning, stacklevel=2)
    res = sim.run(progress)
    df = res.to_frame()
    df.attrs["counters"] = dict(res.counters)
    df.attrs["updates"] = list(res.updates)
    df.attrs["warnings"] = list(res.warnings)
    for w in res.warnings:
        warnings.warn(f"{sc.name}: {w}", RuntimeWarning, stacklevel=2)
    df.attrs["sampled_loop"] = check.to_dict() if check is not None else None
    return df


def linearize(sc, cache_dir=None):
    """The state-space model at the initial configuration (:class:`sadacs.linear.LinearModel`:
    ``A, B, C, D``, ``inputs``, ``outputs``, ``poles()``, ``zeros(i, j)``, ``to_control()``)."""
    from .linear import linearize as _linearize
    from .simulate import Simulator
    return _linearize(Simulator(_as_scenario(sc), cache_dir))


def __getattr__(name):          # the exception types without importing the solver up front
    if name in ("Scenario", "ScenarioError"):
        from . import scenario as _s
        return getattr(_s, name)
    if name == "SimulationFailed":
        from .simulate import SimulationFailed
        return SimulationFailed
    raise AttributeError(f"module 'sadacs' has no attribute {name!r}")
