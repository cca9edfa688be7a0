"""Keep numba's on-disk cache honest across modules.

numba's cache (``cache=True``) checks a compiled function against its own source file only. A
function that compiles in another module's jitted functions or constants (the compiled loop
calls the rigid kernels; the kernels call the SO(3) helpers and index the packed model's
columns) keeps its cached machine code after an edit of that other module alone, and runs the
old arithmetic. :func:`flush_if_dependencies_changed` stamps the sources a module's compiled
functions depend on next to their cache and flushes those functions' cache indices when the
stamp differs, so the next call compiles them afresh.
"""
from __future__ import annotations

import hashlib
from pathlib import Path


def sources_digest(paths) -> str:
    """sha256 over the bytes of ``paths`` (in order; a missing file counts as empty)."""
    h = hashlib.sha256()
    for p in paths:
        try:
            h.update(Path(p).read_bytes())
        except OSError:
            pass
        h.update(b"\0")
    return h.hexdigest()


def flush_if_dependencies_changed(module_name: str, namespace: dict, deps) -> bool:
    """Flush the cache indices of the cached numba functions defined in ``module_name`` (found
    in ``namespace``, the module's globals) when the sources ``deps`` changed since the stamp
    kept beside that cache; returns True if it flushed. A cache directory that cannot be
    written leaves everything as it is (numba then falls back on its own)."""
    caches = []
    for obj in list(namespace.values()):
        cache = getattr(obj, "_cache", None)
        py = getattr(obj, "py_func", None)
        if cache is None or py is None or getattr(py, "__module__", None) != module_name:
            continue
        if not hasattr(cache, "flush") or not hasattr(cache, "cache_path"):
            continue
        caches.append(cache)
    if not caches:
        return False
    digest = sources_digest(deps)
    stamp = Path(caches[0].cache_path) / f"{module_name.rsplit('.', 1)[-1]}.deps.sha256"
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    for cache in caches:
        try:
            cache.flush()
        except OSError:
            pass
    try:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass
    return True
