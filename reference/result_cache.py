"""On-disk cache of reference runs, so that comparisons do not rerun an unchanged reference.

Key: the canonical JSON (:func:`result_key_text`) of the scenario without the fast solver's own
settings (``FAST_ONLY``: the reference does not read them, so an ablation of the fast solver
reuses the reference run), the step setting (a number, or ``"auto"``), the caller's version
string (the runner's version, its settings, Exudyn's version) and :func:`code_version`; the key
is the sha256 of that text. Anything the reference reads (the scene, the loads, the controllers,
the outputs, the sample period, the duration, ``solver.modal_damping``, the reference settings)
changes the JSON, hence the key.

Code version (:func:`code_version`, once per process): a sha256 of the source files of
``REFERENCE_MODULES`` (the reference runner -- ``reference.exudyn_run`` and the modules it is
split into: ``exudyn_settings``, ``exudyn_scene``, ``exudyn_probe``, ``exudyn_integrate`` -- and
model, and every sadacs module it imports: the scenario, the plant, the simulator whose inputs,
loads, controllers and sampling it uses),
Exudyn's version and the reduction code version (:func:`sadacs.craig_bampton.reduction_code_version`: FE, component and
reduction sources, numpy, scipy). An edit to any of these files invalidates every entry.

Entries are ``.npz`` files (``allow_pickle=False``) under ``<root>/reference/`` with root
``$SADACS_CACHE_DIR`` (default ``~/.cache/sadacs``) or the ``cache_dir`` given, named
``<sanitised scenario name>-<key[:40]>.npz``: ``t`` (n,), ``data`` (n, ncols), ``columns``
(unicode array), ``step`` (s), ``meta`` (JSON: counters, wall time of the original run), and the
key it was made from (``cache_key``, ``cache_key_text``, ``cache_version``). An entry is used only
when its stored key equals the requested one (a renamed/swapped file, an entry of other code or
one without a key is absent: recomputed and overwritten). Written to a temporary file unique to
the writer and renamed (atomic), so an interrupted run or two concurrent writers never leave a
half-written entry; a corrupt entry is deleted and recomputed, never trusted.
"""
from __future__ import annotations

import functools
import json
import warnings
from pathlib import Path

import numpy as np

from sadacs.craig_bampton import (atomic_savez, canonical_json, default_cache_dir, key_arrays,
                                  key_digest, reduction_code_version, safe_name, source_digest,
                                  stored_key)

#: modules whose source determines a reference result (hashed into :func:`code_version`): the
#: runner (``reference.exudyn_run`` and the modules it is split into) and every sadacs module in
#: its import closure -- it takes the system, the rigid tree, the input layout, the load profiles,
#: the controller laws and the sampling schedule from ``sadacs.scene.Scene`` and ``sadacs.plant``,
#: so an edit of any of them may change a reference result (``sadacs.plant`` and the rigid
#: package were missing here until December 21: a cached reference could outlive an edit of the
#: load profiles). The fast solver's loop, modes, merge and mode updates are not in the closure
#: (the reference builds a Scene, not a Simulator, since December 22), so editing them keeps the
#: cached references. ``tests/test_caches.py`` checks that the closure is listed. The FE,
#: component and reduction modules enter through :func:`sadacs.craig_bampton.reduction_code_version`.
REFERENCE_MODULES = ("reference.exudyn_run", "reference.exudyn_model", "reference.exudyn_settings",
                     "reference.exudyn_scene", "reference.exudyn_probe", "reference.exudyn_integrate",
                     "reference.result_cache", "sadacs", "sadacs.scenario", "sadacs.system", "sadacs.loads",
                     "sadacs.gimbal", "sadacs.rotations", "sadacs.scene", "sadacs.plant", "sadacs.results",
                     "sadacs.damping", "sadacs.memo", "sadacs.jitcache",
                     "sadacs.rigid", "sadacs.rigid.api", "sadacs.rigid.kernels", "sadacs.rigid.model",
                     "sadacs.rigid.so3")


def cache_root(cache_dir=None, sub: str = "reference") -> Path | None:
    """Directory of a reference-side result cache, or None when caching is disabled
    (``cache_dir=False``). ``cache_dir=None``: ``<sadacs cache>/<sub>`` (``$SADACS_CACHE_DIR``,
    default ``~/.cache/sadacs``, as for the reduction cache); a path: ``<path>/<sub>``."""
    if cache_dir is False:
        return None
    base = default_cache_dir() if cache_dir is None or cache_dir == "" else Path(cache_dir)
    return base / sub


@functools.lru_cache(maxsize=None)
def exudyn_version() -> str:
    try:
        import exudyn
        return str(exudyn.__version__)
    except Exception:  # pragma: no cover
        return "?"


@functools.lru_cache(maxsize=None)
def code_version() -> str:
    """Version of the code that makes a reference result (module doc); once per process."""
    return (f"ref-src={source_digest(REFERENCE_MODULES)[:24]};exudyn={exudyn_version()};"
            f"{reduction_code_version()}")


# hash the sources at import (the reference modules import this one), so that the version
# describes the code this process runs, not a later edit of the files
source_digest(REFERENCE_MODULES)

#: ``[solver]`` keys that only the fast solver reads (the reference integrates every component mode,
#: with its own step, and has no rigid/flexible split)
FAST_ONLY = ("cutoff_hz", "retained_modes", "residual", "update_threshold_deg", "mode_updates",
             "rigid_substeps", "flexible", "damping_model", "inertial_loads")


class ResultKey(str):
    """The sha256 hex digest of a key (a ``str``), with the canonical text it was computed from
    (``.text``) and the code version in it (``.version``)."""

    def __new__(cls, text: str, version: str):
        obj = super().__new__(cls, key_digest(text))
        obj.text = text
        obj.version = version
        return obj

    def __reduce__(self):
        return ResultKey, (self.text, self.version)


class EntryPath(type(Path())):
    """An entry's path that remembers the key it was made for (``.key``, a :class:`ResultKey`),
    so that ``load_entry(path)`` / ``save_entry(path, ...)`` verify / record it."""
    key: ResultKey | None = None


def result_key_text(scenario, step, version: str, code: str | None = None) -> str:
    """Canonical JSON of (scenario less ``FAST_ONLY``, step setting, caller's version, code
    version)."""
    from sadacs.scenario import file_digests
    d = scenario.model_dump(mode="json")
    d["solver"] = {k: v for k, v in d["solver"].items() if k not in FAST_ONLY}
    files = file_digests(scenario)
    if files:           # the content of the FE files a component reads (the scenario names them only)
        d["files"] = files
    return canonical_json({"cache": "reference-result", "scenario": d,
                           "step": "auto" if step == "auto" else repr(float(step)),
                           "version": str(version),
                           "code_version": code_version() if code is None else code})


def result_key(scenario, step, version: str) -> ResultKey:
    """The key (sha256 hex digest, with ``.text``) of a reference result; see :func:`result_key_text`."""
    code = code_version()
    return ResultKey(result_key_text(scenario, step, version, code), code)


def entry_path(root: Path, key: str, name: str = "") -> Path:
    """``<root>/<sanitised name>-<key[:40]>.npz`` (never outside ``root``); carries ``key``."""
    tag = safe_name(name) if name else ""
    path = EntryPath(Path(root) / (f"{tag}-{key[:40]}.npz" if tag else f"{key[:40]}.npz"))
    path.key = key if isinstance(key, ResultKey) else None
    return path


def _requested(path: Path, key) -> ResultKey | None:
    key = key if key is not None else getattr(path, "key", None)
    return key if isinstance(key, ResultKey) else None


def save_entry(path: Path, t: np.ndarray, columns: list[str], data: np.ndarray, step: float,
               meta: dict, key: ResultKey | None = None) -> None:
    """Write an entry (atomically) with the key it was made from (``key``, default the one the
    path from :func:`entry_path` carries). Without a known key nothing is written (an entry that
    cannot be verified would never be used)."""
    key = _requested(path, key)
    if key is None:
        warnings.warn(f"{path}: no cache key known for this entry; not written")
        return
    arrays = dict(t=np.asarray(t, float), data=np.asarray(data, float),
                  columns=np.array(list(columns), dtype=str), step=np.array(float(step)),
                  meta=np.array(json.dumps(meta, default=_json_default)))
    arrays.update(key_arrays(str(key), key.text, key.version))
    atomic_savez(Path(path), arrays)


def load_entry(path: Path, key: ResultKey | None = None):
    """(t, columns, data, step, meta), or None if absent, made from another key (left to be
    overwritten) or unreadable/inconsistent (then deleted).

    The requested key is ``key`` or the one the path from :func:`entry_path` carries; the stored
    digest, canonical text and code version must all equal it. Without a requested key the entry
    must at least be the one its file name claims (stored digest = the name's digest part, and
    the digest of the stored text)."""
    path = Path(path) if not isinstance(path, Path) else path
    if not path.exists():
        return None
    want = _requested(path, key)
    try:
        with np.load(path, allow_pickle=False) as z:
            got = stored_key(z)
            if got is None:
                return None
            if want is not None:
                if got != (str(want), want.text, want.version):
                    return None
            elif key_digest(got[1]) != got[0] or not path.stem.endswith(got[0][:40]):
                return None
            t, cols, data = z["t"].copy(), [str(c) for c in z["columns"]], z["data"].copy()
            out = (t, cols, data, float(z["step"]), json.loads(str(z["meta"])))
        if t.ndim != 1 or data.shape != (len(t), len(cols)) or not np.all(np.isfinite(t)) \
                or np.any(np.diff(t) <= 0):
            raise ValueError("inconsistent table")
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
