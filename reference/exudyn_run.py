"""The Exudyn reference run: a scenario integrated fully nonlinearly (``sadacs reference FILE``).

The scene is :func:`reference.exudyn_model.build_exudyn` (FFRF bodies carrying Exudyn's HCB modes
of the same components, rigid bodies, hinges as revolute joints, ring bodies for 2-3 free axes).
The modules below add the loads, the controllers, the time integration and the output channels,
with the same definitions as the fast solver (``sadacs.scene.Scene``: input layout,
open-loop inputs ``u_open``, command tables ``tabulate``, controller law ``control_law``).

The code is split by role, without import cycles (each module imports only the ones listed before
it):

* ``reference.exudyn_settings``: :class:`ReferenceSettings`, ``DEFAULT_SETTINGS``,
  :class:`ReferenceRun`, :class:`ReferenceFailed`, ``CODE_VERSION`` and the Exudyn import;
* ``reference.exudyn_scene``: the scene with its loads and inputs (how u is realised in
  Exudyn, the structural damping);
* ``reference.exudyn_probe``: the output channels read from the running system, and
  :func:`momentum`;
* ``reference.exudyn_integrate``: :func:`run_fixed`, one run at a fixed step (samples,
  restarts at breakpoints, ZOH controllers, the integrator's settings);
* this module: :func:`run_reference`, the public entry point (result cache, ``step="auto"``
  refinement measured by :func:`output_change`). It re-exports the names other code imports
  from here (``ReferenceSettings``, ``DEFAULT_SETTINGS``, ``ReferenceFailed``, ``ReferenceRun``,
  ``exudyn_module_name``, ``run_fixed``, ``momentum``, ``_modal_damping_matrix``).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from sadacs.craig_bampton import CACHE_VERSION as CB_VERSION
from sadacs.scenario import Scenario
from sadacs.results import SimulationResult
from sadacs.scene import Scene

from . import result_cache
from .exudyn_integrate import run_fixed
from .exudyn_probe import momentum
from .exudyn_scene import _modal_damping_matrix
from .exudyn_settings import (CODE_VERSION, DEFAULT_SETTINGS, ReferenceFailed, ReferenceRun, ReferenceSettings,
                              _exudyn, exudyn_module_name)

# this module's names and those re-exported from the others (imported from here by comparisons/ and tests/)
__all__ = ["run_reference", "output_change", "channel_scales", "run_fixed", "momentum", "ReferenceSettings",
           "DEFAULT_SETTINGS", "ReferenceFailed", "ReferenceRun", "CODE_VERSION", "exudyn_module_name",
           "_modal_damping_matrix"]


# ---------------------------------------------------------------------------------------------
# output change metric (step refinement)
# ---------------------------------------------------------------------------------------------

def channel_scales(columns: list[str], data: np.ndarray, floor: float = 1e-9) -> np.ndarray:
    """Per column, the largest |value| over time and over the components of its channel (so a
    component that stays ~0 is measured against its channel's size), at least ``floor`` (SI units:
    1 nrad, 1 nm; a channel that stays at round-off level does not block a refinement)."""
    groups: dict[str, list[int]] = {}
    for j, c in enumerate(columns):   # hinge columns are scalars; others <channel>.<component>
        groups.setdefault(c if c.startswith("hinge.") else c.rsplit(".", 1)[0], []).append(j)
    sc = np.empty(len(columns))
    amax = np.max(np.abs(data), axis=0) if len(data) else np.zeros(len(columns))
    for idx in groups.values():
        sc[idx] = max(float(amax[idx].max()), floor)
    return sc


def output_change(a: SimulationResult, b: SimulationResult) -> float:
    """max over columns of max_t |a - b| / scale (scales of ``b``, see :func:`channel_scales`)."""
    if a.columns != b.columns or a.data.shape != b.data.shape:
        raise ValueError("output_change: the runs have different tables")
    sc = channel_scales(b.columns, b.data)
    return float(np.max(np.max(np.abs(a.data - b.data), axis=0) / sc)) if a.data.size else 0.0


# ---------------------------------------------------------------------------------------------
# the public entry point (with the result cache and the "auto" refinement)
# ---------------------------------------------------------------------------------------------

def _version(opts: ReferenceSettings) -> str:
    try:
        exv = _exudyn().__version__
    except Exception:  # pragma: no cover
        exv = "?"
    return f"{CODE_VERSION};exudyn={exv};cb={CB_VERSION};{opts.version()}"


def _from_cache(root, sc: Scenario, step, opts):
    if root is None:
        return None, None
    key = result_cache.result_key(sc, step, _version(opts))
    path = result_cache.entry_path(root, key, sc.name)
    got = result_cache.load_entry(path)
    if got is None:
        return None, path
    t, cols, data, h, meta = got
    counters = dict(meta.get("counters", {}))
    counters["cached"] = True
    res = SimulationResult(t, cols, data, dict(counters), [])
    return ReferenceRun(res, h, float(meta.get("wall_s", counters.get("wall_s", 0.0))), counters), path


def _to_cache(path, run: ReferenceRun) -> None:
    if path is None:
        return
    try:
        result_cache.save_entry(path, run.result.t, run.result.columns, run.result.data, run.step,
                                {"counters": run.counters, "wall_s": run.wall_s})
    except OSError as e:
        from sadacs.craig_bampton import cache_unusable
        cache_unusable(path.parent, e)


def run_reference(sc: Scenario, step=None, progress: bool = False, cache_dir=None, *,
                  use_cache: bool = True, settings: ReferenceSettings | None = None,
                  simulator: Scene | None = None, modes_cache: dict | None = None) -> ReferenceRun:
    """Run a validated scenario in Exudyn, fully nonlinearly; same output table as the fast solver
    (samples ``k * solver.step``, columns ``channel_columns(ch)`` for every output channel).

    step : integration step (s), ``"auto"`` or None (``sc.reference.step``). A fixed step is used
        as ``solver.step / ceil(solver.step / step)``. ``"auto"``: start at ``solver.step / 4`` and
        halve until the outputs change (:func:`output_change`) less than
        ``reference.tolerance`` between two successive steps, not below ``reference.min_step``;
        the finer run of the converged pair is returned and ``counters["auto"]`` lists every
        step with its change and its cost.
    cache_dir : root of the caches (the reduction cache and ``<root>/reference`` for results);
        None: ``$SADACS_CACHE_DIR`` or ``~/.cache/sadacs``; False: no caching at all.
    use_cache : False recomputes (and refreshes the entry); a cached result keeps the original
        run's wall time and counters and says ``cached: True``.
    settings : :class:`ReferenceSettings` (integrator, Newton, modes), default ``DEFAULT_SETTINGS``.
    modes_cache : a dict that keeps Exudyn's component modes (HCB) across calls (a warm start for
        timing); None: computed afresh in this call (a cold start).
    """
    opts = settings or DEFAULT_SETTINGS
    step = sc.reference.step if step is None else step
    root = result_cache.cache_root(cache_dir)
    if use_cache:
        got, _ = _from_cache(root, sc, step, opts)
        if got is not None:
            return got
    sim = simulator or Scene(sc, cache_dir)
    modes_cache = {} if modes_cache is None else modes_cache

    def fixed(h):
        if use_cache:
            got, path = _from_cache(root, sc, h, opts)
            if got is not None:
                return got
        else:
            path = None if root is None else result_cache.entry_path(
                root, result_cache.result_key(sc, h, _version(opts)), sc.name)
        r = run_fixed(sim, h, opts, modes_cache, progress)
        _to_cache(path, r)
        return r

    if step != "auto":
        return fixed(float(step))

    ss = sc.solver.step
    tol, hmin = sc.reference.tolerance, sc.reference.min_step
    h = ss / 4
    prev = fixed(h)
    log = [{"step": prev.step, "change": None, "wall_s": prev.wall_s, "cached": prev.counters.get("cached", False)}]
    converged = False
    while True:
        h_next = prev.step / 2
        if h_next < hmin * (1 - 1e-9):
            break
        cur = fixed(h_next)
        ch = output_change(prev.result, cur.result)
        log.append({"step": cur.step, "change": ch, "wall_s": cur.wall_s,
                    "cached": cur.counters.get("cached", False)})
        prev = cur
        if ch < tol:
            converged = True
            break
    counters = dict(prev.counters)
    counters.update({"auto": log, "auto_converged": converged, "auto_tolerance": tol,
                     "auto_total_wall_s": float(sum(e["wall_s"] for e in log)), "cached": False})
    if not converged:
        import warnings
        warnings.warn(f"{sc.name}: reference step refinement stopped at min_step {hmin:g} s without the "
                      f"outputs changing less than {tol:g} (last change {log[-1]['change']})")
    out = ReferenceRun(replace(prev.result, counters=dict(counters)), prev.step, prev.wall_s, counters)
    if root is not None:
        _to_cache(result_cache.entry_path(root, result_cache.result_key(sc, "auto", _version(opts)), sc.name), out)
    return out
