"""Parameter studies over scenario variants: ``sadacs sweep``.

``--vary KEY=[v1, v2, ...]`` (repeatable; the values a TOML array) spans the Cartesian product
of the given keys; each point is the scenario with those ``--set`` overrides, run by the fast
solver. Every point is validated before any run starts (a bad key or value refuses the whole
sweep, naming it). Each run gives one row: the overrides, the cost counters and, for every
output column, its minimum, maximum and final value. Runs go one after another, or on a Dask
scheduler: ``--workers N`` (local processes) or ``--scheduler ADDRESS`` (a running cluster).
"""
from __future__ import annotations

import itertools
import tomllib

import numpy as np

from .scenario import ScenarioError, load_scenario


def parse_vary(items: list[str]) -> list[tuple[str, list]]:
    out = []
    for item in items:
        if "=" not in item:
            raise ScenarioError(f"--vary {item!r}: expected KEY=[v1, v2, ...]")
        key, text = item.split("=", 1)
        try:
            vals = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError as e:
            raise ScenarioError(f"--vary {key}: {text!r} is not a TOML array ({e})") from None
        if not isinstance(vals, list) or not vals:
            raise ScenarioError(f"--vary {key}: give a non-empty TOML array of values")
        out.append((key.strip(), vals))
    return out


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def points(path, vary, overrides=(), variant=None) -> list[list[str]]:
    """Override lists of every point; each is validated now (raises ScenarioError)."""
    keys = [k for k, _ in vary]
    pts = []
    for combo in itertools.product(*[v for _, v in vary]):
        ov = list(overrides) + [f"{k}={_toml(v)}" for k, v in zip(keys, combo)]
        load_scenario(path, ov, variant)
        pts.append(ov)
    return pts


def run_point(path, overrides, variant, cache_dir=None) -> dict:
    """One sweep point: the fast solver, summarised."""
    from .simulate import simulate
    sc = load_scenario(path, overrides, variant)
    try:
        r = simulate(sc, cache_dir, progress=False)
    except RuntimeError as e:        # a diverged point is a result, not a crash of the sweep
        return {"status": f"failed: {e}"}
    row = {"status": "ok"}
    for k in ("steps", "rhs_evals", "eigensolutions", "mode_updates", "setup_s", "loop_s"):
        row[k] = r.counters[k]
    for j, c in enumerate(r.columns):
        col = r.data[:, j]
        row[f"{c}.min"] = float(np.min(col))
        row[f"{c}.max"] = float(np.max(col))
        row[f"{c}.final"] = float(col[-1])
    return row


def sweep(path, vary, overrides=(), variant=None, workers: int = 1, scheduler: str | None = None,
          cache_dir=None, progress=True):
    """Run every point; returns a pandas DataFrame (one row per point)."""
    import pandas as pd

    pts = points(path, vary, overrides, variant)
    keys = [k for k, _ in vary]
    if scheduler or workers > 1:
        try:
            import dask
        except ImportError:
            raise SystemExit("sweep: --workers/--scheduler need Dask (pip install dask[distributed])") from None
        tasks = [dask.delayed(run_point)(path, ov, variant, cache_dir) for ov in pts]
        if scheduler:
            from dask.distributed import Client
            with Client(scheduler) as client:
                rows = client.gather(client.compute(tasks))
        else:
            rows = dask.compute(*tasks, scheduler="processes", num_workers=workers)
    else:
        rows = []
        it = pts
        if progress:
            from tqdm import tqdm
            it = tqdm(pts, unit="run", leave=False)
        for ov in it:
            rows.append(run_point(path, ov, variant, cache_dir))
    table = []
    for ov, row in zip(pts, rows):
        vals = {k: o.split("=", 1)[1] for k, o in zip(keys, ov[len(ov) - len(keys):])}
        table.append({**vals, **row})
    return pd.DataFrame(table)
