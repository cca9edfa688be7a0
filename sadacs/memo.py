"""Results kept per tuple of immutable objects (a system, its components, a layout), recognised
by identity: such objects are neither hashable by value nor changed after construction."""
from __future__ import annotations


def by_identity(store: dict, objs: tuple, build, tag=None, limit: int = 64):
    """``build()``, computed once per ``objs`` (and ``tag``) and kept in ``store``; the objects
    are held with the result, so an id reused after one is freed is not mistaken for it."""
    key = (tag,) + tuple(id(o) for o in objs)
    hit = store.get(key)
    if hit is None or any(a is not b for a, b in zip(hit[0], objs)):
        if len(store) >= limit:
            store.clear()
        hit = store[key] = (objs, build())
    return hit[1]
