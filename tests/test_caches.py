"""The on-disk caches (reductions, reference results, beam truth) trust only the key stored in an
entry, never its file name: swapped entries, entries of other code, corrupt entries and
concurrent writers; user names in file names; ``cache_dir`` reaching every cache."""
from __future__ import annotations

import os
import shutil
import threading
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pytest

import sadacs.craig_bampton as cb
from reference import result_cache as rcache
from sadacs.components import box_component
from sadacs.craig_bampton import (StaleEntry, load_reduced, reduce_cached, reduce_component,
                                  reduction_key, reduction_key_text, save_reduced)
from sadacs.scenario import BoxComponent, Material, load_scenario

ROOT = Path(__file__).resolve().parents[1]
HUB_PLATE = ROOT / "comparisons" / "scenarios" / "hub-plate.toml"
AL = Material(E=70e9, nu=0.33, rho=2700.0)


def plate(divisions=(4, 1, 1), n_modes=3, name="plate"):
    spec = BoxComponent(shape="box", size=[2.0, 0.2, 0.02], corner=[0.0, -0.1, -0.01],
                        divisions=list(divisions), element="hex27", material="al",
                        fixed_interface_modes=n_modes, interfaces={"root": {"face": "x-"}},
                        sensors={"tip": {"point": [2.0, 0.0, 0.0]}})
    return box_component(name, spec, AL)


def swap(a: Path, b: Path) -> None:
    tmp = a.with_name("swap.tmp")
    os.replace(a, tmp)
    os.replace(b, a)
    os.replace(tmp, b)


def same_reduction(a, b):
    assert a.n_nodes == b.n_nodes and a.name == b.name
    for f in ("M", "K", "omega_fixed", "interface_maps", "sensor_maps", "com", "inertia"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


# ---------------------------------------------------------------------------------------------
# reduction cache
# ---------------------------------------------------------------------------------------------


def test_a_cache_hit_assembles_nothing_and_a_rewritten_entry_is_read_again(tmp_path, monkeypatch):
    """The key of a box component comes from its shell (mesh and node sets, no matrices): equal to
    the assembled component's, so a hit needs no assembly; the entry read once is kept in memory
    only while its file is unchanged (a rewritten file is read again, a corrupt one recomputed)."""
    from sadacs import fe
    from sadacs.system import build_system
    spec = plate().spec["component"]
    box = BoxComponent(**spec)
    full, shell = box_component("plate", box, AL), box_component("plate", box, AL, matrices=False)
    assert shell.M is None and shell.K is None
    assert reduction_key_text(shell) == reduction_key_text(full)
    sc = load_scenario(HUB_PLATE, ["components.plate.divisions=[3,1,1]"])
    first = build_system(sc, tmp_path)                       # a miss: assembled and reduced
    calls = []
    real = fe.assemble
    monkeypatch.setattr(fe, "assemble", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = build_system(sc, tmp_path)
    assert calls == [], "a cache hit must not assemble the FE model"
    same_reduction(again.comps[1], first.comps[1])
    with pytest.raises(ValueError):                           # shared entries are read-only
        again.comps[1].M[0, 0] = 1.0
    (f,) = [p for p in tmp_path.glob("*.npz") if "plate" in p.name]
    f.write_bytes(f.read_bytes()[:100])                       # corrupt: recomputed, not served from memory
    third = build_system(sc, tmp_path)
    assert calls, "a corrupt entry must be rebuilt (assembled again), not served from memory"
    same_reduction(third.comps[1], first.comps[1])

def test_reduction_entry_stores_its_full_key(tmp_path):
    comp = plate()
    reduce_cached(comp, tmp_path)
    (f,) = tmp_path.glob("*.npz")
    with np.load(f, allow_pickle=False) as z:
        key, text, version = (str(z[k][()]) for k in cb.KEY_FIELDS)
    assert key == reduction_key(comp) == cb.key_digest(text)
    assert text == reduction_key_text(comp)
    assert version == cb.reduction_code_version() and version in text
    assert f.name == f"plate-{key[:32]}.npz"


def test_swapped_reduction_entries_are_recomputed(tmp_path):
    """Renaming one entry to the other's name (both ways) must not return the other mesh."""
    a, b = plate((4, 1, 1)), plate((6, 1, 1))
    fresh_a, fresh_b = reduce_component(a), reduce_component(b)
    assert fresh_a.n_nodes != fresh_b.n_nodes
    reduce_cached(a, tmp_path)
    reduce_cached(b, tmp_path)
    pa = cb.reduction_path(tmp_path, a, reduction_key(a))
    pb = cb.reduction_path(tmp_path, b, reduction_key(b))
    swap(pa, pb)
    for comp, fresh in ((a, fresh_a), (b, fresh_b)):
        stats = {}
        got = reduce_cached(comp, tmp_path, stats=stats)
        assert stats == {"cache_rejected": 1, "reductions": 1}
        same_reduction(got, fresh)
    # the rewritten entries are the right ones again and are used
    for comp, fresh in ((a, fresh_a), (b, fresh_b)):
        stats = {}
        same_reduction(reduce_cached(comp, tmp_path, stats=stats), fresh)
        assert stats == {"cache_hits": 1}


def test_swap_through_the_cli_reports_the_right_mesh(tmp_path, capsys):
    """The issue's case: ``sadacs modes`` after the two entries were swapped."""
    import json

    from sadacs.cli import main
    cache = tmp_path / "c"

    def nodes(*extra):
        assert main(["modes", str(HUB_PLATE), "--json", "--cache-dir", str(cache),
                     "--set", "components.plate.fixed_interface_modes=3", *extra]) == 0
        d = json.loads(capsys.readouterr().out)["components"]["plate"]
        return d["nodes"], d["fixed_interface_hz"]

    small = ["--set", "components.plate.divisions=[4,1,1]"]
    big = ["--set", "components.plate.divisions=[6,1,1]"]
    first = nodes(*small), nodes(*big)
    files = sorted(cache.glob("plate-*.npz"))
    assert len(files) == 2
    swap(*files)
    assert (nodes(*small), nodes(*big)) == first


def test_a_changed_code_version_is_not_used(tmp_path, monkeypatch):
    comp = plate()
    rc = reduce_cached(comp, tmp_path)
    (old,) = tmp_path.glob("*.npz")
    monkeypatch.setattr(cb, "reduction_code_version", lambda: "cb-1;src=changed")
    assert "src=changed" in reduction_key_text(comp) and reduction_key(comp) not in old.name
    # even under the new key's name, the old entry (made by the "old" code) is not used
    new = cb.reduction_path(tmp_path, comp, reduction_key(comp))
    shutil.copy(old, new)
    with pytest.raises(StaleEntry):
        load_reduced(new, reduction_key(comp), reduction_key_text(comp))
    stats = {}
    same_reduction(reduce_cached(comp, tmp_path, stats=stats), rc)
    assert stats == {"cache_rejected": 1, "reductions": 1}
    with np.load(new, allow_pickle=False) as z:
        assert str(z["cache_version"]) == "cb-1;src=changed"


def test_code_version_follows_the_source(tmp_path, monkeypatch):
    v = cb.reduction_code_version()
    assert v.startswith(cb.CACHE_VERSION + ";") and f"numpy={np.__version__}" in v and "scipy=" in v
    assert cb.reduction_code_version() is v                  # once per process
    pkg = tmp_path / "cachever_probe"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "mod.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    digest = cb.source_digest.__wrapped__
    d1 = digest(("cachever_probe.mod",))
    (pkg / "mod.py").write_text("X = 2\n")
    assert digest(("cachever_probe.mod",)) != d1
    # and the reference result version contains the reduction one (FE/reduction edits reach it)
    assert cb.reduction_code_version() in rcache.code_version()
    assert f"exudyn={rcache.exudyn_version()}" in rcache.code_version()


def test_an_entry_without_a_key_is_not_used(tmp_path):
    comp = plate()
    rc = reduce_component(comp)
    path = cb.reduction_path(tmp_path, comp, reduction_key(comp))
    save_reduced(path, rc)                                   # the old format: no key stored
    stats = {}
    reduce_cached(comp, tmp_path, stats=stats)
    assert stats == {"cache_rejected": 1, "reductions": 1}
    same_reduction(load_reduced(path, reduction_key(comp), reduction_key_text(comp)), rc)   # rewritten


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_corrupt_reduction_entry_is_deleted_and_recomputed(tmp_path, damage):
    comp = plate()
    rc = reduce_cached(comp, tmp_path)
    (f,) = tmp_path.glob("*.npz")
    raw = f.read_bytes()
    f.write_bytes({"garbage": b"not an npz", "truncated": raw[: len(raw) // 2], "empty": b""}[damage])
    stats = {}
    same_reduction(reduce_cached(comp, tmp_path, stats=stats), rc)
    assert stats == {"reductions": 1}
    stats = {}
    reduce_cached(comp, tmp_path, stats=stats)
    assert stats == {"cache_hits": 1}


def _gated(go, fn, args):
    go.wait(30)
    fn(*args)


def _writers(fn, args, k=4, processes=False):
    """``k`` writers (threads, or forked processes, all started before any thread of the test)
    that wait for a common start signal; returns go() -> starts them and waits for them."""
    if processes:
        ctx = get_context("fork")
        sig = ctx.Event()
        ws = [ctx.Process(target=_gated, args=(sig, fn, args)) for _ in range(k)]
    else:
        sig = threading.Event()
        ws = [threading.Thread(target=_gated, args=(sig, fn, args)) for _ in range(k)]
    for w in ws:
        w.start()

    def go():
        sig.set()
        for w in ws:
            w.join(60)
        if processes:
            assert [w.exitcode for w in ws] == [0] * k
    return go


def _hammer(path, check, go):
    """Run the writers while a reader keeps loading the entry: every load is valid; at the end
    the entry is valid and no temporary file is left."""
    errors = []
    stop = threading.Event()

    def reader():
        while not stop.is_set():
            try:
                if path.exists():
                    check()
            except Exception as e:   # pragma: no cover - the failure being tested for
                errors.append(e)

    t = threading.Thread(target=reader)
    t.start()
    try:
        go()
    finally:
        stop.set()
        t.join()
    assert errors == []
    check()
    assert [p.name for p in path.parent.iterdir() if p != path] == []   # no temporary left


def _write_many(path, rc, key, text, n):
    for _ in range(n):
        save_reduced(Path(path), rc, key, text)


def test_concurrent_writers_of_one_reduction_entry(tmp_path):
    comp = plate()
    rc = reduce_component(comp)
    key, text = reduction_key(comp), reduction_key_text(comp)
    path = cb.reduction_path(tmp_path, comp, key)

    def check():
        same_reduction(load_reduced(path, key, text), rc)

    for processes in (False, True):
        _hammer(path, check, _writers(_write_many, (path, rc, key, text, 15), processes=processes))
    stats = {}
    reduce_cached(comp, tmp_path, stats=stats)
    assert stats == {"cache_hits": 1}


@pytest.mark.parametrize("name", ["../../x", "a/b", "/abs/evil", "..", "ünï cødé", "x" * 300, "-"])
def test_component_names_never_leave_the_cache_dir(tmp_path, name):
    cache = tmp_path / "deep" / "cache"
    comp = plate(name=name)
    rc = reduce_cached(comp, cache)
    assert rc.name == name
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert len(files) == 1 and files[0].parent == cache
    tag = files[0].name.rsplit("-", 1)[0]
    assert tag == cb.safe_name(name) and len(tag) <= 40
    assert all(c.isascii() and (c.isalnum() or c in "_-") for c in files[0].stem)
    stats = {}
    reduce_cached(comp, cache, stats=stats)
    assert stats == {"cache_hits": 1}


def test_names_that_sanitise_alike_stay_apart(tmp_path):
    """'a/b' and 'a_b' share a file-name tag; the key (which names the component) separates them."""
    x, y = plate(name="a/b"), plate(name="a_b")
    assert cb.safe_name(x.name) == cb.safe_name(y.name)
    assert reduce_cached(x, tmp_path).name == "a/b"
    assert reduce_cached(y, tmp_path).name == "a_b"
    assert reduce_cached(x, tmp_path).name == "a/b"
    assert len(list(tmp_path.glob("*.npz"))) == 2


# ---------------------------------------------------------------------------------------------
# reference result cache (entry level, no Exudyn run)
# ---------------------------------------------------------------------------------------------

def scene(duration=0.1, *extra):
    return load_scenario(HUB_PLATE, [f"solver.duration={duration}", "components.plate.divisions=[4,1,1]",
                                     "components.plate.fixed_interface_modes=2", *extra])


def table(duration, h=0.005):
    t = h * np.arange(int(round(duration / h)) + 1)
    return t, ["a", "b"], np.column_stack([np.sin(t), np.cos(t) * duration])


def put(root, sc, duration, step=0.005, version="v"):
    key = rcache.result_key(sc, step, version)
    path = rcache.entry_path(root, key, sc.name)
    t, cols, data = table(duration)
    rcache.save_entry(path, t, cols, data, step, {"counters": {"steps": len(t)}, "wall_s": 1.0})
    return key, path


def test_result_entry_stores_its_full_key(tmp_path):
    sc = scene()
    key, path = put(tmp_path, sc, 0.1)
    assert isinstance(key, str) and key == cb.key_digest(key.text) and len(key) == 64
    assert '"step":"0.005"' in key.text and rcache.code_version() in key.text
    assert '"cutoff_hz"' not in key.text                       # FAST_ONLY stays out of the key
    with np.load(path, allow_pickle=False) as z:
        assert tuple(str(z[k]) for k in cb.KEY_FIELDS) == (str(key), key.text, rcache.code_version())
    t, cols, data, step, meta = rcache.load_entry(path)
    assert t[-1] == pytest.approx(0.1) and cols == ["a", "b"] and step == 0.005
    # the same entry through a plain path (no key attached) or an explicit key
    assert rcache.load_entry(Path(str(path))) is not None
    assert rcache.load_entry(Path(str(path)), key) is not None
    # fast-solver-only settings do not change the key; anything the reference reads does
    assert rcache.result_key(scene(0.1, "solver.cutoff_hz=99"), 0.005, "v") == key
    assert rcache.result_key(scene(0.2), 0.005, "v") != key
    assert rcache.result_key(sc, "auto", "v") != key and rcache.result_key(sc, 0.005, "w") != key


def test_swapped_result_entries_are_not_used(tmp_path):
    k1, p1 = put(tmp_path, scene(0.1), 0.1)
    k2, p2 = put(tmp_path, scene(0.2), 0.2)
    assert rcache.load_entry(p1)[0][-1] == pytest.approx(0.1)
    assert rcache.load_entry(p2)[0][-1] == pytest.approx(0.2)
    swap(p1, p2)
    assert rcache.load_entry(p1) is None and rcache.load_entry(p2) is None
    assert rcache.load_entry(Path(str(p1))) is None             # without a key: the name's own check
    # what is stored is judged by its own key, not by where it lies
    assert rcache.load_entry(p1, k2)[0][-1] == pytest.approx(0.2)
    assert p1.exists() and p2.exists()                          # left to be overwritten, not deleted
    # recomputed and rewritten: right again
    put(tmp_path, scene(0.1), 0.1)
    assert rcache.load_entry(p1)[0][-1] == pytest.approx(0.1)


def test_changed_reference_code_version_is_not_used(tmp_path, monkeypatch):
    sc = scene()
    key, path = put(tmp_path, sc, 0.1)
    monkeypatch.setattr(rcache, "code_version", lambda: "ref-src=changed")
    new = rcache.result_key(sc, 0.005, "v")
    assert new != key and "ref-src=changed" in new.text
    assert rcache.load_entry(path, new) is None
    shutil.copy(path, rcache.entry_path(tmp_path, new, sc.name))   # even under the new name
    assert rcache.load_entry(rcache.entry_path(tmp_path, new, sc.name)) is None


@pytest.mark.parametrize("damage", ["garbage", "truncated", "table"])
def test_corrupt_result_entry_is_deleted(tmp_path, damage):
    sc = scene()
    key, path = put(tmp_path, sc, 0.1)
    if damage == "table":     # readable, right key, inconsistent table: also corrupt
        t, cols, data = table(0.1)
        rcache.save_entry(path, t, cols + ["c"], data, 0.005, {})
    else:
        raw = path.read_bytes()
        path.write_bytes(b"junk" if damage == "garbage" else raw[: len(raw) // 2])
    assert rcache.load_entry(path) is None and not path.exists()


def test_result_entry_without_a_known_key_is_not_written(tmp_path):
    t, cols, data = table(0.1)
    with pytest.warns(UserWarning, match="no cache key"):
        rcache.save_entry(tmp_path / "x.npz", t, cols, data, 0.005, {})
    assert list(tmp_path.iterdir()) == []


def _save_result_many(root, sc, duration, n):
    for _ in range(n):
        put(root, sc, duration)


def test_concurrent_writers_of_one_result_entry(tmp_path):
    sc = scene()
    key = rcache.result_key(sc, 0.005, "v")
    path = rcache.entry_path(tmp_path, key, sc.name)

    def check():
        t, cols, data, step, meta = rcache.load_entry(path)
        assert t[-1] == pytest.approx(0.1) and data.shape == (21, 2)

    for processes in (False, True):
        _hammer(path, check, _writers(_save_result_many, (tmp_path, sc, 0.1, 15), processes=processes))


@pytest.mark.parametrize("name", ["../../x", "a/b/../../..", "/etc/passwd", "ü" * 100])
def test_scenario_names_never_leave_the_result_dir(tmp_path, name):
    root = tmp_path / "reference"
    sc = scene()
    key = rcache.result_key(sc, 0.005, "v")
    path = rcache.entry_path(root, key, name)
    assert path.parent == root and len(path.name) <= 40 + 1 + 40 + 4
    t, cols, data = table(0.1)
    rcache.save_entry(path, t, cols, data, 0.005, {})
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == [path]
    assert rcache.load_entry(path) is not None


# ---------------------------------------------------------------------------------------------
# real runs: Exudyn reference and beam truth (small and short)
# ---------------------------------------------------------------------------------------------

def test_swapped_reference_runs_are_rerun(tmp_path):
    from reference.exudyn_run import run_reference
    a, b = scene(0.1), scene(0.2)
    ra = run_reference(a, step=0.005, cache_dir=tmp_path)
    rb = run_reference(b, step=0.005, cache_dir=tmp_path)
    files = sorted((tmp_path / "reference").glob("*.npz"))
    assert len(files) == 2
    swap(*files)
    for sc, first, end in ((a, ra, 0.1), (b, rb, 0.2)):
        again = run_reference(sc, step=0.005, cache_dir=tmp_path)
        assert not again.counters["cached"]
        assert again.result.t[-1] == pytest.approx(end) and again.result.data.shape == first.result.data.shape
        # Exudyn reruns agree to its Newton tolerance, not bit for bit
        np.testing.assert_allclose(again.result.data, first.result.data, rtol=1e-5, atol=1e-9)
    assert run_reference(a, step=0.005, cache_dir=tmp_path).counters["cached"]


def test_swapped_beam_truth_entries_are_recomputed(tmp_path):
    from reference.beam_truth import run_spin_up_truth
    kw = dict(n_elements=4, duration=0.5, step=1e-2, cache_dir=tmp_path)
    a, b = run_spin_up_truth(W=6.0, **kw), run_spin_up_truth(W=4.0, **kw)
    files = sorted((tmp_path / "beam_truth").glob("*.npz"))
    assert len(files) == 2
    swap(*files)
    for W, first in ((6.0, a), (4.0, b)):
        again = run_spin_up_truth(W=W, **kw)
        assert not again.attrs["from_cache"] and again.attrs["key"] == first.attrs["key"]
        np.testing.assert_array_equal(again.to_numpy(), first.to_numpy())
    assert run_spin_up_truth(W=6.0, **kw).attrs["from_cache"]


def test_cache_dir_false_disables_and_a_path_holds_every_cache(tmp_path, monkeypatch):
    from reference.beam_truth import run_spin_up_truth
    from reference.exudyn_run import run_reference
    env = tmp_path / "env"
    monkeypatch.setenv("SADACS_CACHE_DIR", str(env))
    sc = scene(0.05)
    assert not run_reference(sc, step=0.005, cache_dir=False).counters["cached"]
    assert not run_reference(sc, step=0.005, cache_dir=False).counters["cached"]
    kw = dict(n_elements=4, duration=0.2, step=1e-2)
    assert not run_spin_up_truth(cache_dir=False, **kw).attrs["from_cache"]
    assert not run_spin_up_truth(cache_dir=False, **kw).attrs["from_cache"]
    assert not env.exists()
    mine = tmp_path / "mine"
    run_reference(sc, step=0.005, cache_dir=mine)
    run_spin_up_truth(cache_dir=mine, **kw)
    assert not env.exists()
    assert len(list(mine.glob("plate-*.npz"))) == 1                    # the reduction
    assert len(list((mine / "reference").glob("*.npz"))) == 1
    assert len(list((mine / "beam_truth").glob("*.npz"))) == 1
    assert run_reference(sc, step=0.005, cache_dir=mine).counters["cached"]
    # None: $SADACS_CACHE_DIR
    run_reference(sc, step=0.005)
    assert len(list((env / "reference").glob("*.npz"))) == 1 and len(list(env.glob("plate-*.npz"))) == 1


def test_cli_reference_honours_cache_dir(tmp_path, monkeypatch, capsys):
    from comparisons.cli import main
    env = tmp_path / "env"
    monkeypatch.setenv("SADACS_CACHE_DIR", str(env))
    args = ["reference", str(HUB_PLATE), "--set", "solver.duration=0.05", "--set",
            "components.plate.divisions=[4,1,1]", "--set", "components.plate.fixed_interface_modes=2",
            "--step", "0.005", "-q"]
    assert main(args + ["--cache-dir", "none", "-o", str(tmp_path / "a.csv")]) == 0
    assert not env.exists()
    mine = tmp_path / "mine"
    assert main(args + ["--cache-dir", str(mine), "-o", str(tmp_path / "b.csv")]) == 0
    assert main(args + ["--cache-dir", str(mine), "-o", str(tmp_path / "c.csv")]) == 0
    assert "from the result cache" in capsys.readouterr().err
    assert not env.exists() and len(list((mine / "reference").glob("*.npz"))) == 1


def test_a_compiled_function_depends_on_the_modules_it_compiles_in(tmp_path, monkeypatch):
    """numba checks a cached function against its own file only; sadacs.jitcache puts a digest
    of the sources it compiles in (the loop: the rigid kernels) into its cache's source stamp, so
    an entry saved with other dependency sources is stale (whichever process saved it)."""
    from sadacs.jitcache import source_digest, stamp_dependencies

    def dispatcher(module):
        py = type("F", (), {"__module__": module})
        cache_file = type("CacheFile", (), {"_source_stamp": (123.0, 456)})()
        return type("Dispatcher", (), {"_cache": type("Cache", (), {"_cache_file": cache_file})(), "py_func": py})()

    monkeypatch.syspath_prepend(str(tmp_path))
    dep = tmp_path / "jitcache_dep_kernels.py"
    dep.write_text("A = 1\n")
    mine, other = dispatcher("pkg.loop"), dispatcher("pkg.other")
    ns = {"run": mine, "imported": other}
    deps = ("jitcache_dep_kernels",)
    assert stamp_dependencies("pkg.loop", ns, deps) is True
    one = mine._cache._cache_file._source_stamp
    assert one == ((123.0, 456), source_digest(deps))
    assert other._cache._cache_file._source_stamp == (123.0, 456)          # only this module's
    stamp_dependencies("pkg.loop", ns, deps)                                # idempotent
    assert mine._cache._cache_file._source_stamp == one
    dep.write_text("A = 2\n")                                              # another process's view
    source_digest.cache_clear()
    fresh = dispatcher("pkg.loop")
    stamp_dependencies("pkg.loop", {"run": fresh}, deps)
    assert fresh._cache._cache_file._source_stamp != one


def test_the_compiled_loop_and_kernels_depend_on_their_compiled_in_modules():
    import sadacs.inertial
    import sadacs.loop
    import sadacs.rigid.kernels
    from sadacs.jitcache import source_digest
    rigid = ("sadacs.rigid.kernels", "sadacs.rigid.so3", "sadacs.rigid.model")
    for fn, deps in ((sadacs.loop.run_samples, (*rigid, "sadacs.inertial")),
                     (sadacs.inertial.fields_at, rigid),
                     (sadacs.rigid.kernels._step_entry, ("sadacs.rigid.so3", "sadacs.rigid.model"))):
        assert fn._cache._cache_file._source_stamp[1] == source_digest(deps)


def test_the_reference_code_version_covers_the_runners_import_closure():
    """Every sadacs or reference module the reference runner imports (in a fresh interpreter, so
    nothing else was loaded before) is hashed into the reference results' code version
    (``REFERENCE_MODULES``) or the reductions' (``REDUCTION_MODULES``): an edit of any module the
    reference takes its inputs from invalidates its cached results. (sadacs.plant, the load
    profiles and input layout, was not hashed until this test was written.)"""
    closure = _reference_closure("reference.exudyn_run")
    assert "sadacs.plant" in closure and "reference.exudyn_scene" in closure     # the probe works
    hashed = set(rcache.REFERENCE_MODULES) | set(cb.REDUCTION_MODULES) | {"reference"}
    assert closure <= hashed, sorted(closure - hashed)


def _reference_closure(*runners) -> set:
    """The sadacs and reference modules that importing the ``runners`` loads, in a fresh
    interpreter."""
    import subprocess
    import sys
    code = (f"import sys, {', '.join(runners)}\n"
            "print('\\n'.join(sorted(m for m, v in sys.modules.items() if m.split('.')[0] in "
            "('sadacs', 'reference') and getattr(v, '__file__', None))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_the_references_import_nothing_of_the_fast_loop():
    """The references take the scene (``sadacs.scene``: system, rigid tree, plant, sampling,
    controller laws), not the fast solver: the loop, the flexible model, the merge and the modes
    are outside their import closure, so an edit of those keeps every cached reference (they
    were inside until the reference stopped building a ``Simulator``)."""
    fast = {"sadacs.simulate", "sadacs.loop", "sadacs.flexible", "sadacs.merge", "sadacs.modes"}
    closure = _reference_closure("reference.exudyn_run", "reference.pinocchio_run")
    assert "sadacs.scene" in closure                                          # the probe works
    assert not closure & fast, sorted(closure & fast)


def test_a_cache_that_cannot_be_written_is_said_once(tmp_path):
    """A cache folder that cannot be written (here a file where the folder should be) leaves the
    run uncached, and the user is told so once (every run was uncached and silent)."""
    import warnings

    import sadacs.craig_bampton as cbm
    from sadacs.scenario import load_scenario
    from sadacs.system import build_system
    blocker = tmp_path / "cache"
    blocker.write_text("a file, not a folder")
    cbm._UNUSABLE_WARNED.discard(str(blocker))
    sc = load_scenario("comparisons/scenarios/hub-plate.toml", ["components.plate.divisions=[4,1,1]"], "ci")
    with pytest.warns(RuntimeWarning, match="cannot be written"):
        build_system(sc, cache_dir=blocker)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        build_system(sc, cache_dir=blocker)                 # said once per folder


def test_a_reduction_says_it_is_running(tmp_path, caplog):
    """A component reduced (a cache miss) says so on the 'sadacs' logger, with its size, and how
    long it took; a cache hit says nothing (a 30,000-node reduction ran 47 s in silence)."""
    import logging

    from sadacs.scenario import load_scenario
    from sadacs.system import build_system
    sc = load_scenario("comparisons/scenarios/hub-plate.toml", ["components.plate.divisions=[4,1,1]"], "ci")
    with caplog.at_level(logging.INFO, logger="sadacs"):
        build_system(sc, cache_dir=tmp_path)
    text = caplog.text
    assert "component plate: assembling and reducing" in text and "reduced in" in text
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="sadacs"):
        build_system(sc, cache_dir=tmp_path)                 # from the cache
    assert "reducing" not in caplog.text
