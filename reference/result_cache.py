"""On-disk cache of reference runs, so that comparisons do not rerun an unchanged reference.

Key: sha256 of the scenario's JSON without the fast solver's own settings (``FAST_ONLY``: the
reference does not read them, so an ablation of the fast solver reuses the reference run), the
step setting (a number, or ``"auto"``) and a code version string (the runner's version, Exudyn's
version and the reduction code's). Anything the reference reads (the scene, the loads, the
controllers, the outputs, the sample period, the duration, ``solver.modal_damping``, the reference
settings) changes the JSON, hence the key.

Entries are ``.npz`` files (``allow_pickle=False``) under ``<root>/reference/`` with root
``$SADACS_CACHE_DIR`` (default ``~/.cache/sadacs``) or the ``cache_dir`` given: ``t`` (n,),
``data`` (n, ncols), ``columns`` (unicode array), ``step`` (s), ``meta`` (JSON: counters, wall
time of the original run). Written to a temporary file and renamed, so an interrupted run never
leaves a half-written entry; a corrupt entry is deleted and recomputed, never trusted.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from sadacs.craig_bampton import default_cache_dir


def cache_root(cache_dir=None, sub: str = "reference") -> Path | None:
    """Directory of a reference-side result cache, or None when caching is disabled
    (``cache_dir=False``). ``cache_dir=None``: ``<sadacs cache>/<sub>`` (``$SADACS_CACHE_DIR``,
    default ``~/.cache/sadacs``, as for the reduction cache); a path: ``<path>/<sub>``."""
    if cache_dir is False:
        return None
    base = default_cache_dir() if cache_dir is None else Path(cache_dir)
    return base / sub


#: ``[solver]`` keys that only the fast solver reads (the reference integrates every component mode,
#: with its own step, and has no rigid/flexible split)
FAST_ONLY = ("cutoff_hz", "retained_modes", "residual", "update_threshold_deg", "mode_updates",
             "rigid_substeps", "flexible")


def result_key(scenario, step, version: str) -> str:
    """sha256 hex digest of (scenario JSON less ``FAST_ONLY``, step setting, code version)."""
    d = scenario.model_dump(mode="json")
    d["solver"] = {k: v for k, v in d["solver"].items() if k not in FAST_ONLY}
    h = hashlib.sha256()
    h.update(json.dumps(d, sort_keys=True).encode())
    h.update(b"\0step=")
    h.update(("auto" if step == "auto" else repr(float(step))).encode())
    h.update(b"\0version=")
    h.update(version.encode())
    return h.hexdigest()


def entry_path(root: Path, key: str, name: str = "") -> Path:
    tag = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:40]
    return root / (f"{tag}-{key[:40]}.npz" if tag else f"{key[:40]}.npz")


def save_entry(path: Path, t: np.ndarray, columns: list[str], data: np.ndarray, step: float,
               meta: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part.npz")
    np.savez(tmp, t=np.asarray(t, float), data=np.asarray(data, float),
             columns=np.array(list(columns), dtype=str), step=np.array(float(step)),
             meta=np.array(json.dumps(meta, default=_json_default)))
    os.replace(tmp, path)


def load_entry(path: Path):
    """(t, columns, data, step, meta) or None if absent or unreadable (then deleted)."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            out = (z["t"].copy(), [str(c) for c in z["columns"]], z["data"].copy(), float(z["step"]),
                   json.loads(str(z["meta"])))
        return out
    except Exception:   # a corrupt entry is recomputed, never trusted
        path.unlink(missing_ok=True)
        return None


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)
