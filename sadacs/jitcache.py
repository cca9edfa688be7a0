"""Keep numba's on-disk cache honest across modules.

numba's cache (``cache=True``) checks a compiled function against its own source file only (its
modification time and size, the "source stamp" stored in the cache index). A function that
compiles in another module's jitted functions or constants (the compiled loop calls the rigid
kernels; the kernels call the SO(3) helpers and index the packed model's columns) keeps its
cached machine code after an edit of that other module alone, and runs the old arithmetic.
:func:`stamp_dependencies` makes the source stamp of a module's cached functions
include a digest of the sources they depend on: an index written by a process that saw other
dependency sources is then stale for this one, whatever order the processes ran in.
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


def stamp_dependencies(module_name: str, namespace: dict, deps) -> bool:
    """Make the cached numba functions defined in ``module_name`` (found in ``namespace``, the
    module's globals) depend on the sources ``deps``: their cache files' source stamp becomes
    ``(numba's stamp, sha256 of deps)``, so entries saved with other dependency sources are not
    loaded (and are overwritten). Returns True if any function was stamped. If numba's cache
    internals are not as expected (another numba version), falls back on flushing the cache
    indices when a stamp file beside the cache differs from the digest."""
    caches = []
    for obj in list(namespace.values()):
        cache = getattr(obj, "_cache", None)
        py = getattr(obj, "py_func", None)
        if cache is None or py is None or getattr(py, "__module__", None) != module_name:
            continue
        caches.append(cache)
    if not caches:
        return False
    digest = sources_digest(deps)
    stamped = False
    legacy = []
    for cache in caches:
        cf = getattr(cache, "_cache_file", None)
        if cf is not None and hasattr(cf, "_source_stamp"):
            if not (isinstance(cf._source_stamp, tuple) and len(cf._source_stamp) == 2
                    and cf._source_stamp[1] == digest and isinstance(cf._source_stamp[0], tuple)):
                cf._source_stamp = (cf._source_stamp, digest)
            stamped = True
        elif hasattr(cache, "flush") and hasattr(cache, "cache_path"):
            legacy.append(cache)
    if legacy:
        stamp = Path(legacy[0].cache_path) / f"{module_name.rsplit('.', 1)[-1]}.deps.sha256"
        try:
            fresh = stamp.read_text() == digest
        except OSError:
            fresh = False
        if not fresh:
            for cache in legacy:
                try:
                    cache.flush()
                except OSError:
                    pass
            try:
                stamp.parent.mkdir(parents=True, exist_ok=True)
                stamp.write_text(digest)
            except OSError:
                pass
        stamped = True
    return stamped
