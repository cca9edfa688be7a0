"""sadacs sweep: the Cartesian product of varied keys, validated before any run."""
from __future__ import annotations

import pytest

from sadacs.scenario import ScenarioError, load_scenario
from sadacs.sweep import parse_vary, sweep

from .test_scenario import HUB_PLATE


def test_sweep_runs_every_point_and_summarises():
    df = sweep(HUB_PLATE, parse_vary(["solver.cutoff_hz=[10.0, 60.0]", "solver.residual=[true, false]"]),
               ["solver.duration=0.5"], "ci", progress=False)
    assert len(df) == 4 and set(df["status"]) == {"ok"}
    # the rigid angle does not depend on the flexible settings; the sensor deflection does
    assert df["hinge.shoulder.rigid2.final"].nunique() == 1
    assert df["sensor.panel.tip.disp.z.max"].nunique() > 1


def test_bad_point_refuses_the_whole_sweep_before_running():
    with pytest.raises(ScenarioError, match="solver.cutof"):
        sweep(HUB_PLATE, parse_vary(["solver.cutof=[1, 2]"]), [], "ci", progress=False)
    with pytest.raises(ScenarioError, match="TOML array"):
        parse_vary(["solver.cutoff_hz=[1,"])


def test_sweep_on_a_dask_cluster_bound_to_loopback_equals_the_local_sweep():
    distributed = pytest.importorskip("distributed")
    vary = parse_vary(["loads.0.profile.peak=[10.0, 20.0]"])
    local = sweep(HUB_PLATE, vary, ["solver.duration=0.2"], "ci", progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        remote = sweep(HUB_PLATE, vary, ["solver.duration=0.2"], "ci", scheduler=cluster.scheduler_address,
                       progress=False)
    assert len(remote) == 2 and set(remote["status"]) == {"ok"}
    col = "hinge.shoulder.angle2.final"
    assert remote[col].tolist() == pytest.approx(local[col].tolist(), rel=1e-12)
    # twice the torque, nearly twice the angle (the configuration-dependent inertia: 2e-5 off)
    assert remote[col].iloc[1] == pytest.approx(2 * remote[col].iloc[0], rel=1e-4)


# --- sweeps that lose nothing: the journal, SIGINT, resume ---------------------------------

import json  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import pandas as pd  # noqa: E402

from sadacs.sweep import JOURNAL_FORMAT, JournalMismatch, Sweep, default_journal  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FAST = ["solver.duration=0.05"]                                          # ~0.02 s a point
SLOW = ["solver.duration=0.5", "solver.step=2e-4", "reference.step=2e-4"]  # ~0.7 s a point
VARY4 = "loads.0.profile.peak=[10.0, 20.0, 30.0, 40.0]"
TIMING = ("setup_s", "loop_s", "eigensolutions")   # eigensolutions: the plant cache a process shares between points


def _cmd(out, *extra, overrides=SLOW, vary=(VARY4,)):
    cmd = [sys.executable, "-m", "sadacs.cli", "sweep", str(HUB_PLATE), "--variant", "ci", "-q"]
    for o in overrides:
        cmd += ["--set", o]
    for v in vary:
        cmd += ["--vary", v]
    return cmd + ["-o", str(out), *extra]


def _env():
    return dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _points_in(journal: Path) -> list[dict]:
    """The point lines of a journal (whole lines only: a torn last one is not a point)."""
    raw = journal.read_bytes()
    lines = raw.split(b"\n")[:-1]               # the part after the last newline is torn or empty
    return [json.loads(ln) for ln in lines[1:] if ln.strip()]


def _interrupt_after(cmd, journal: Path, sig, n=1, timeout=180):
    """Start the CLI, send ``sig`` once the journal holds ``n`` points; (returncode, stderr)."""
    p = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    try:
        while p.poll() is None and time.monotonic() - t0 < timeout:
            if journal.exists() and len(_points_in(journal)) >= n:
                p.send_signal(sig)
                break
            time.sleep(0.02)
        _, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return p.returncode, err


def _run(cmd):
    r = subprocess.run(cmd, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    return r.returncode, r.stderr


def _same_table(a: pd.DataFrame, b: pd.DataFrame):
    assert list(a.columns) == list(b.columns) and len(a) == len(b)
    for c in a.columns:
        if c in TIMING:
            continue
        if pd.api.types.is_float_dtype(a[c]):
            assert a[c].tolist() == pytest.approx(b[c].tolist(), rel=1e-10, abs=1e-300), c
        else:
            assert a[c].tolist() == b[c].tolist(), c


def test_a_sweep_killed_by_sigkill_resumes_with_only_the_missing_points(tmp_path):
    out = tmp_path / "out.csv"
    journal = default_journal(out)
    assert journal == tmp_path / "out.csv.journal.jsonl"
    rc, err = _interrupt_after(_cmd(out), journal, signal.SIGKILL)
    assert rc == -signal.SIGKILL, err
    assert not out.exists()                     # killed: no table, but the journal keeps the points
    done = _points_in(journal)
    k = len(done)
    assert 1 <= k < 4, "the sweep finished before it could be killed: make the points slower"
    head = json.loads(journal.read_text().splitlines()[0])
    assert head["format"] == JOURNAL_FORMAT and head["variant"] == "ci" and head["points"] == 4
    assert all(e["row"]["status"] == "ok" and e["of"] == 4 and len(e["digest"]) == 64 for e in done)
    assert [e["index"] for e in done] == list(range(k))

    rc, err = _run(_cmd(out))
    assert rc == 0, err
    assert f"{k} of 4 points already done" in err and f"running the other {4 - k}" in err
    assert f"4 runs ({k} from the journal, {4 - k} run now)" in err
    assert not journal.exists()                 # complete: the journal is gone

    clean = tmp_path / "clean.csv"
    from sadacs.simulate import write_table
    write_table(sweep(HUB_PLATE, parse_vary([VARY4]), SLOW, "ci", progress=False), clean)
    resumed, ref = pd.read_csv(out), pd.read_csv(clean)
    assert resumed["loads.0.profile.peak"].tolist() == [10.0, 20.0, 30.0, 40.0]   # the point order
    _same_table(resumed, ref)


def test_sigint_writes_the_finished_points_exits_130_and_the_rerun_completes(tmp_path):
    out = tmp_path / "out.csv"
    journal = default_journal(out)
    rc, err = _interrupt_after(_cmd(out), journal, signal.SIGINT)
    assert rc == 130, err
    assert "Traceback" not in err
    k = len(_points_in(journal))
    assert 1 <= k < 4
    assert f"interrupted: {k} of 4 points finished" in err and "rerun the same command to resume" in err
    partial = pd.read_csv(out)
    assert len(partial) == k and set(partial["status"]) == {"ok"}
    assert partial["loads.0.profile.peak"].tolist() == [10.0, 20.0, 30.0, 40.0][:k]
    # the partial output next to its journal is rewritten by the resumed run (no --force needed)
    rc, err = _run(_cmd(out))
    assert rc == 0, err
    assert f"{k} of 4 points already done" in err
    full = pd.read_csv(out)
    assert len(full) == 4 and set(full["status"]) == {"ok"}
    _same_table(full.iloc[:k].reset_index(drop=True), partial)
    assert not journal.exists()


def test_sigint_on_local_dask_workers_stops_cleanly(tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "out.csv"
    journal = default_journal(out)
    rc, err = _interrupt_after(_cmd(out, "--workers", "2", vary=(VARY4, "solver.residual=[true, false]")),
                               journal, signal.SIGINT)
    assert rc == 130, err
    # the sweep handles the interrupt: no traceback of its own (a KeyboardInterrupt, a frame of
    # sadacs). Dask's worker processes, torn down with tasks in flight, may log a cancelled
    # callback's traceback from tornado's IO loop (seen 3 times in ~60 runs of this test on a busy
    # machine; the sweep quiets its own process's event-loop loggers then)
    tracebacks = err.split("Traceback (most recent call last):")[1:]
    assert not any("KeyboardInterrupt" in tb or "/sadacs/" in tb or "sweep.py" in tb for tb in tracebacks), err
    k = len(_points_in(journal))
    assert 1 <= k < 8 and f"interrupted: {k} of 8 points finished" in err
    assert len(pd.read_csv(out)) == k


def test_a_journal_of_other_scenario_content_or_variant_is_refused_unless_force(tmp_path, capsys):
    sc = tmp_path / "hp.toml"
    shutil.copy(HUB_PLATE, sc)
    journal = tmp_path / "j.jsonl"
    vary = parse_vary(["loads.0.profile.peak=[10.0, 20.0]"])
    first = sweep(sc, vary, FAST, "ci", progress=False, journal=journal)
    assert len(_points_in(journal)) == 2        # the library call leaves its journal in place
    with pytest.raises(JournalMismatch, match="variant 'ci'"):
        Sweep(sc, vary, FAST, None, journal=journal)
    sc.write_text(sc.read_text() + "\n# edited\n")
    with pytest.raises(JournalMismatch, match="other content of the scenario file.*--force"):
        Sweep(sc, vary, FAST, "ci", journal=journal)
    # the CLI: exit code 2 and the message, before any run; the journal untouched
    from sadacs.cli import main
    out = tmp_path / "o.csv"
    argv = ["sweep", str(sc), "--variant", "ci", "--set", FAST[0], "--vary", "loads.0.profile.peak=[10.0, 20.0]",
            "-o", str(out), "--journal", str(journal), "-q"]
    assert main(argv) == 2
    assert "does not belong to this sweep" in capsys.readouterr().err
    assert not out.exists() and len(_points_in(journal)) == 2
    # --force discards it and runs everything
    assert main(argv + ["--force"]) == 0
    err = capsys.readouterr().err
    assert "discarded the journal" in err and "2 runs -> " in err and not journal.exists()
    again = pd.read_csv(out)
    assert len(again) == len(first) == 2
    col = "hinge.shoulder.angle2.final"
    assert again[col].tolist() == pytest.approx(first[col].tolist(), rel=1e-10)
    # a file that is no journal is never touched, even with --force
    journal.write_text("precious,data\n1,2\n")
    assert main(argv + ["--force"]) == 2
    assert "not a sadacs sweep journal" in capsys.readouterr().err
    assert journal.read_text() == "precious,data\n1,2\n"


def test_the_cli_refuses_a_journal_holding_another_sweeps_points_unless_force(tmp_path, capsys):
    """A journal with finished points of another sweep (another --set here) is not reused by
    the command line: completing this sweep would overwrite the output and delete the journal,
    and the other sweep's points with it (a newcomer lost 22 of 24 interrupted points so)."""
    from sadacs.cli import main
    journal = tmp_path / "j.jsonl"
    vary = parse_vary(["loads.0.profile.peak=[10.0, 20.0]"])
    sweep(HUB_PLATE, vary, FAST, "ci", progress=False, journal=journal)        # the other sweep's
    out = tmp_path / "o.csv"
    argv = ["sweep", str(HUB_PLATE), "--variant", "ci", "--set", FAST[0], "--set", "solver.cutoff_hz=20.0",
            "--vary", "loads.0.profile.peak=[10.0, 20.0]", "-o", str(out), "--journal", str(journal), "-q"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "holds 2 finished point(s) of another sweep" in err and "--force" in err
    assert not out.exists() and len(_points_in(journal)) == 2               # nothing touched
    assert main(argv + ["--force"]) == 0 and len(pd.read_csv(out)) == 2


def test_a_journal_of_more_values_is_refused_before_any_resume_message(tmp_path, capsys):
    """A sweep with fewer --vary values than its journal holds is refused (exit 2) without first
    saying it resumes ("resuming ... running the other 0", then the refusal)."""
    from sadacs.cli import main
    journal = tmp_path / "j.jsonl"
    sweep(HUB_PLATE, parse_vary(["loads.0.profile.peak=[10.0, 20.0]"]), FAST, "ci", progress=False, journal=journal)
    out = tmp_path / "o.csv"
    argv = ["sweep", str(HUB_PLATE), "--variant", "ci", "--set", FAST[0], "--vary", "loads.0.profile.peak=[10.0]",
            "-o", str(out), "--journal", str(journal), "-q"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {HUB_PLATE}: journal {journal} holds 1 finished point(s) of another sweep"), err
    assert "resuming" not in err and "ignored" not in err
    assert not out.exists() and len(_points_in(journal)) == 2
    msgs = []
    with pytest.raises(JournalMismatch, match="holds 1 finished point"):
        Sweep(HUB_PLATE, parse_vary(["loads.0.profile.peak=[10.0]"]), FAST, "ci", journal=journal, log=msgs.append,
              keep_foreign=False)
    assert msgs == []
    s = Sweep(HUB_PLATE, parse_vary(["loads.0.profile.peak=[10.0]"]), FAST, "ci", journal=journal)   # unlocked
    s.close()


def test_numeric_varied_values_are_stored_as_numbers(tmp_path):
    """A varied key whose values are all numbers is a numeric column (Parquet held the strings
    '10', '20.5'), in Parquet and CSV alike; other keys keep their TOML text."""
    from sadacs.cli import main
    tables = {}
    for suffix in (".parquet", ".csv"):
        out = tmp_path / f"o{suffix}"
        assert main(["sweep", str(HUB_PLATE), "--variant", "ci", "--set", FAST[0], "-q",
                     "--vary", "loads.0.profile.peak=[10, 20.5]", "--vary", 'solver.damping_model=["system"]',
                     "-o", str(out)]) == 0
        tables[suffix] = pd.read_parquet(out) if suffix == ".parquet" else pd.read_csv(out)
    for df in tables.values():
        col = df["loads.0.profile.peak"]
        assert pd.api.types.is_float_dtype(col) and col.tolist() == [10.0, 20.5]
    assert tables[".parquet"]["solver.damping_model"].tolist() == ['"system"'] * 2


def test_resume_keeps_failed_points_ignores_foreign_ones_and_drops_a_torn_line(tmp_path, capsys):
    journal = tmp_path / "j.jsonl"
    msgs = []
    df = sweep(HUB_PLATE, parse_vary(["loads.0.profile.peak=[10.0, 1e9]"]), FAST, "ci", progress=False,
               journal=journal)
    assert df["status"].iloc[0] == "ok" and df["status"].iloc[1].startswith("failed:")
    with open(journal, "ab") as f:              # a SIGKILL during the write of a line
        f.write(b'{"index": 2, "of": 3, "digest"')
    # a diverged point is a result: not rerun; a point of another --vary is ignored
    s = Sweep(HUB_PLATE, parse_vary(["loads.0.profile.peak=[1e9, 30.0]"]), FAST, "ci", journal=journal,
              log=msgs.append)
    try:
        assert s.resumed == 1 and s.pending == [1]
        text = "\n".join(msgs)
        assert "dropped a torn last line" in text
        assert "1 of 2 points already done (0 ok, 1 failed, kept)" in text
        assert "ignored 1 point(s) that are not in this sweep" in text
        assert journal.read_bytes().endswith(b"\n")     # truncated to its last whole line
        with pytest.raises(JournalMismatch, match="in use by another sweep"):
            Sweep(HUB_PLATE, parse_vary(["loads.0.profile.peak=[1e9, 30.0]"]), FAST, "ci", journal=journal)
        s.run(progress=True)                    # the bar starts at the resumed points
        assert s.ran == 1
        bar = capsys.readouterr().err
        assert "1/2" in bar and "0/2" not in bar
        t = s.table()
        assert t["loads.0.profile.peak"].tolist() == [1e9, 30.0]
        assert t["status"].iloc[0].startswith("failed:") and t["status"].iloc[1] == "ok"
    finally:
        s.close()
    assert len(_points_in(journal)) == 3


def test_a_sweep_on_a_dask_scheduler_journals_each_point_as_it_completes(tmp_path):
    distributed = pytest.importorskip("distributed")
    journal = tmp_path / "j.jsonl"
    vary = parse_vary(["loads.0.profile.peak=[10.0, 20.0, 30.0]"])
    local = sweep(HUB_PLATE, vary, FAST, "ci", progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = sweep(HUB_PLATE, vary, FAST, "ci", scheduler=cluster.scheduler_address, progress=False,
                       journal=journal)
    assert sorted(e["index"] for e in _points_in(journal)) == [0, 1, 2]
    _same_table(remote, local)
    # everything journalled: a rerun needs no scheduler at all
    s = Sweep(HUB_PLATE, vary, FAST, "ci", journal=journal)
    try:
        assert s.resumed == 3 and s.pending == []
        s.run(scheduler="tcp://127.0.0.1:1", progress=False)
        _same_table(s.table(), local)
    finally:
        s.close()


def test_points_of_one_plant_share_it_and_give_the_rows_of_separate_runs():
    """Gain and load variants share the system and exact-configuration flexible models (plant_key); what changes the
    plant (an analog servo's gain is a hinge stiffness, the cutoff) does not share it; a shared
    plant gives the same row as a run of its own, with fewer eigensolutions."""
    from sadacs import sweep as sw
    from sadacs.simulate import plant_key, simulate
    cls = "comparisons/scenarios/closed-loop-slew.toml"
    spin = "comparisons/scenarios/spin-up-beam.toml"
    base = load_scenario(cls, ["solver.duration=3"], "ci")
    same = [["controllers.0.kp=150", "solver.duration=4"], ["controllers.1.kd=10"]]
    for ov in same:
        assert plant_key(load_scenario(cls, ov, "ci")) == plant_key(base), ov
    assert plant_key(load_scenario(cls, ["solver.cutoff_hz=5"], "ci")) != plant_key(base)
    s0 = load_scenario(spin, [], "ci")
    assert plant_key(load_scenario(spin, ["controllers.spin.kp=2e6"], "ci")) != plant_key(s0)   # analog servo
    sw._PLANTS.clear()
    ovs = [["solver.duration=3", f"controllers.0.kp={kp}"] for kp in (250.0, 300.0, 350.0)]
    rows = [sw.run_point(cls, ov, "ci") for ov in ovs]
    assert len(sw._PLANTS) == 1 and rows[-1]["eigensolutions"] < rows[0]["eigensolutions"]
    alone = simulate(load_scenario(cls, ovs[-1], "ci"), progress=False)
    for j, c in enumerate(alone.columns):
        assert rows[-1][f"{c}.final"] == float(alone.data[-1, j])          # the same run, to the bit


def test_dask_chunks_cover_every_point_once_and_stay_small():
    from sadacs.sweep import CHUNK_MAX, chunk_size
    for n in (1, 2, 3, 7, 40, 999, 1000, 5000):
        for slots in (1, 2, 8):
            size = chunk_size(n, slots)
            assert 1 <= size <= CHUNK_MAX
            chunks = [list(range(n))[c:c + size] for c in range(0, n, size)]
            assert sum(chunks, []) == list(range(n))
            # the smallest chunks that make at most four tasks per worker slot, unless capped
            smallest = next(c for c in range(1, n + 1) if -(-n // c) <= 4 * slots)
            assert size == min(CHUNK_MAX, smallest)


def test_chunks_of_several_points_on_a_dask_cluster_equal_the_local_sweep():
    """9 points on one worker slot go out as 3 chunks of 3 (sadacs.sweep.chunk_size)."""
    distributed = pytest.importorskip("distributed")
    from sadacs.sweep import chunk_size
    vary = parse_vary(["loads.0.profile.peak=[10.0, 12.0, 14.0, 16.0, 18.0, 20.0, 22.0, 24.0, 26.0]"])
    assert chunk_size(9, 1) == 3
    local = sweep(HUB_PLATE, vary, FAST, "ci", progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        remote = sweep(HUB_PLATE, vary, FAST, "ci", scheduler=cluster.scheduler_address, progress=False)
    assert len(remote) == 9
    _same_table(remote, local)


def test_an_interrupt_while_a_chunk_is_recorded_keeps_its_other_rows(monkeypatch):
    """A SIGINT raised after the first row of a returned chunk (Sweep._record): the chunk's
    other rows, finished, are kept by the harvest, not dropped (a fake Dask client that runs
    each task at once)."""
    import types
    import sadacs.sweep as sw

    class Future:
        def __init__(self, value):
            self.value, self.status = value, "finished"

        def result(self, timeout=None):
            return self.value

        def release(self):
            pass

    class Client:
        def __init__(self, *a, **k):
            pass

        def nthreads(self):
            return {"w": 1}

        def submit(self, fn, *args, pure=False):
            return Future(fn(*args))

        def cancel(self, futures):
            pass

        def close(self, timeout=None):
            pass

    fake = types.ModuleType("distributed")
    fake.Client, fake.LocalCluster, fake.as_completed = Client, None, lambda fs: iter(fs)
    monkeypatch.setitem(sys.modules, "distributed", fake)
    monkeypatch.setattr(sw, "run_points", lambda path, points, variant, cache_dir=None, scenarios=None:
                        [{"status": "ok", "point": ov[-1]} for ov in points])
    vary = parse_vary(["loads.0.profile.peak=[" + ", ".join(f"{10.0 + i}" for i in range(12)) + "]"])
    s = Sweep(HUB_PLATE, vary, FAST, "ci")
    assert sw.chunk_size(12, 1) == 3
    record = Sweep._record

    def interrupting(self, i, row):
        self._sigint_pending = True          # a Ctrl-C arrives while the first row is recorded
        monkeypatch.setattr(Sweep, "_record", record)
        record(self, i, row)

    monkeypatch.setattr(Sweep, "_record", interrupting)
    monkeypatch.setattr(s, "_prev_handler", signal.default_int_handler)
    with pytest.raises(KeyboardInterrupt):
        s._run_dask(s.pending, 1, "tcp://fake:1", None, None)
    # every point had finished: all are recorded, each once, with its own row
    assert sorted(s.rows) == list(range(12))
    assert [s.rows[i]["point"] for i in range(12)] == [s.points[i][-1] for i in range(12)]


def test_the_summary_line_counts_failed_points(tmp_path, capsys):
    """A sweep whose point diverged completes (a failed point is a result, exit 0) and its summary
    line says how many failed and why the first did: it read "sweep: 2 runs -> OUT"."""
    from sadacs.cli import main
    out = tmp_path / "s.csv"
    assert main(["sweep", str(HUB_PLATE), "--variant", "ci", "-q", "--vary", "loads.0.profile.peak=[10.0, 1e9]",
                 "-o", str(out)] + sum((["--set", f] for f in FAST), [])) == 0
    err = capsys.readouterr().err
    assert "sweep: 2 runs, 1 of them failed (see the status column; the first: failed:" in err, err


def test_a_ctrl_c_inside_compiled_code_is_an_interruption_not_a_crash(tmp_path, capsys, monkeypatch):
    """A SIGINT whose KeyboardInterrupt is raised while numba's dispatcher is in C comes out as a
    SystemError caused by it: the sweep is interrupted (exit 130, the finished points written,
    resumable), not stopped by an error with exit 1 (as it was in CI, by the timing of a signal)."""
    import sadacs.sweep as sw
    from sadacs.cli import main
    original, calls = sw.run_point, []

    def point(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            err = SystemError("CPUDispatcher(<function _euler_and_Pi>) returned a result with an exception set")
            raise err from KeyboardInterrupt()
        return original(*a, **k)
    monkeypatch.setattr(sw, "run_point", point)
    out = tmp_path / "s.csv"
    rc = main(["sweep", str(HUB_PLATE), "--variant", "ci", "-q", "--vary", "loads.0.profile.peak=[10.0, 20.0, 30.0]",
               "-o", str(out)] + sum((["--set", f] for f in FAST), []))
    err = capsys.readouterr().err
    assert rc == 130, err
    assert "interrupted: 1 of 3 points finished" in err and "rerun the same command to resume" in err
    assert len(pd.read_csv(out)) == 1
    # and an error that is not an interruption still stops the sweep as an error
    calls.clear()
    monkeypatch.setattr(sw, "run_point", lambda *a, **k: (_ for _ in ()).throw(SystemError("broken")))
    with pytest.raises(SystemError, match="broken"):
        main(["sweep", str(HUB_PLATE), "--variant", "ci", "-q", "--vary", "loads.0.profile.peak=[10.0, 20.0]",
              "-o", str(tmp_path / "t.csv")] + sum((["--set", f] for f in FAST), []))
