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

import functools
import hashlib
import importlib.util
from pathlib import Path


@functools.lru_cache(maxsize=None)
def source_digest(modules: tuple[str, ...]) -> str:
    """sha256 hex digest of the source files (bytes) of the named modules, in the given order.
    Computed once per process per module tuple; the modules are located, not imported anew.
    (Also the code version of the reduction and reference caches.)"""
    h = hashlib.sha256()
    for name in modules:
        spec = importlib.util.find_spec(name)
        origin = getattr(spec, "origin", None)
        h.update(name.encode() + b"\0")
        try:
            h.update(Path(origin).read_bytes())
        except (OSError, TypeError):    # no source file: the name alone (and the hand constant)
            h.update(b"?")
        h.update(b"\0")
    return h.hexdigest()


def stamp_dependencies(module_name: str, namespace: dict, deps: tuple[str, ...]) -> bool:
    """Make the cached numba functions defined in ``module_name`` (found in ``namespace``, the
    module's globals) depend on the modules ``deps`` (names): their cache files' source stamp
    becomes ``(numba's stamp, source_digest(deps))``, so entries saved with other dependency
    sources are not loaded (and are overwritten). Returns True if any function was stamped. A
    function whose cache does not have numba's expected internals (another numba version) has
    its caching disabled: compiled every run, never stale."""
    digest = source_digest(tuple(deps))
    stamped = False
    for obj in list(namespace.values()):
        cache = getattr(obj, "_cache", None)
        py = getattr(obj, "py_func", None)
        if cache is None or py is None or getattr(py, "__module__", None) != module_name:
            continue
        cf = getattr(cache, "_cache_file", None)
        if cf is None or not hasattr(cf, "_source_stamp"):
            cache.disable()
            continue
        stamp = cf._source_stamp
        if not (isinstance(stamp, tuple) and len(stamp) == 2 and stamp[1] == digest and isinstance(stamp[0], tuple)):
            cf._source_stamp = (stamp, digest)
        stamped = True
    return stamped
