"""sadacs compare: a converged reference with an error bar, fair timing, headlines from channels
with signal, failures reported as failures."""
from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from comparisons.cli import main
from comparisons.compare import _matched_step, compare_scenario

LIB = "comparisons/scenarios"


@pytest.fixture(scope="module")
def hub_plate(tmp_path_factory):
    out = tmp_path_factory.mktemp("hub-plate")
    return out, compare_scenario(f"{LIB}/hub-plate.toml", out, variant="ci", repeats=3, progress=lambda m: None)


def test_hub_plate_reference_error_is_below_a_tenth_of_the_headline(hub_plate):
    out, s = hub_plate
    assert not s["failed"]
    h, ref = s["headline"], s["reference"]
    # the worst flexible-part error, on a channel whose flexible part both codes define
    assert h["metric"] == "flex_nrms" and not h["column"].startswith(("body.", "hinge.shoulder.rigid"))
    assert 0.05 < h["value"] < 0.2                     # measured 0.118 (sensor.hub.center.rot.y)
    assert ref["converged"] and ref["error"] <= 0.1 * h["value"]
    assert ref["production_step"] >= ref["truth_step"]
    log = pd.read_csv(out / "reference.csv")
    refined = log[log["role"] == "refinement"]
    assert len(refined) >= 3 and (refined["step"].diff().dropna() < 0).all()      # refined, coarse to fine
    # every run the matched-accuracy search added is listed with its error (it was not)
    searched = log[log["role"] == "matched-accuracy search"]
    assert set(log["role"]) <= {"refinement", "matched-accuracy search"} and searched["error"].notna().all()
    matched = {r["kind"]: r for r in s["speed"]}["matched accuracy"]["reference_step"]
    assert np.isclose(log["step"], matched, rtol=1e-9).any()           # the matched step is among them
    report = (out / "report.md").read_text()
    assert "estimated error" in report and "converged" in report


def test_the_fast_solvers_envelope_warnings_reach_the_report(hub_plate, tmp_path, monkeypatch):
    """A warning of the fast solver's run (its validity envelope) is in the compare report and
    summary (`sadacs compare` dropped them: a spinning beam 91 % off its reference carried none);
    hub-plate warns of nothing."""
    from sadacs.simulate import Simulator
    assert hub_plate[1]["warnings"] == []
    monkeypatch.setattr(Simulator, "envelope_warnings", staticmethod(lambda env: ["a flexible body spun (test)"]))
    s = compare_scenario(f"{LIB}/hub-plate.toml", tmp_path, variant="ci", repeats=1, progress=lambda m: None)
    assert s["warnings"] == ["a flexible body spun (test)"]
    assert "The fast solver's run warned" in (tmp_path / "report.md").read_text()


def test_hub_plate_table_and_ablations(hub_plate):
    out, s = hub_plate
    t = pd.read_csv(out / "table.csv")
    row = {(r.run, r.column): r for r in t.itertuples()}
    sad = row[("sadacs", "hinge.shoulder.angle2")]
    off = row[("flexible part off (rigid tree only)", "hinge.shoulder.angle2")]
    no23 = row[("no residual (eq 23 off)", "hinge.shoulder.angle2")]
    # the total metric cannot tell a solver without its flexible part from sadacs ...
    assert off.nrms < 5e-3
    # ... the flexible-part metric can: its error is its whole flexible motion
    assert off.flex_nrms > 0.25 and off.flex_nrms > 3 * sad.flex_nrms
    assert no23.flex_nrms > 1.5 * sad.flex_nrms
    assert sad.ref_error < 0.1 * sad.flex_nrms
    assert (t["flex_signal"][t["column"].str.startswith("body.")] == "total only").all()
    assert any(p.name.startswith("fig_early_response") for p in out.iterdir())


def test_hub_plate_timing_is_cold_and_warm_with_spread(hub_plate):
    out, s = hub_plate
    kinds = {r["kind"]: r for r in s["speed"]}
    assert set(kinds) == {"production", "matched accuracy"}
    for r in kinds.values():
        assert r["repeats"] == 3
        assert r["reference_cold_s"] > 0 and r["reference_warm_s"] > 0
        assert r["sadacs_cold_s"] >= r["sadacs_warm_s"] * 0.5
        lo, hi = map(float, r["sadacs_cold_range"].split("-"))
        # (the range is printed to 3 significant digits: a median at 0.101693 of a minimum 0.10169
        # printed 0.102 is inside it)
        assert lo * (1 - 5e-3) <= r["sadacs_cold_s"] <= hi * (1 + 5e-3)
        assert r["speedup_warm"] == pytest.approx(r["reference_warm_s"] / r["sadacs_warm_s"])
    # the matched-accuracy reference is at least as coarse as production, and no worse than sadacs
    m = kinds["matched accuracy"]
    assert m["reference_step"] >= kinds["production"]["reference_step"]
    assert m["reference_error"] <= m["sadacs_error"]


def test_matched_accuracy_searches_both_directions():
    def run_at(h):
        return SimpleNamespace(step=h, result=SimpleNamespace(to_frame=lambda: h))

    def refi(prod):
        steps = [1e-3, 5e-4, 2.5e-4]
        err = lambda h: 2e4 * h ** 2                          # a second-order reference
        return SimpleNamespace(errors={h: err(h) for h in steps}, production_step=prod, steps=steps,
                               error_of=err)
    sc = SimpleNamespace(solver=SimpleNamespace(step=4e-3))
    quiet = lambda m: None
    # coarser: from 2.5e-4 (error 1.25e-3) up to the coarsest step whose error is below E = 0.03
    assert _matched_step(sc, refi(2.5e-4), run_at, 0.03, quiet)[0] == pytest.approx(1e-3)
    # finer: the production step's error 5e-3 exceeds E = 2e-3, so the search refines
    s, e = _matched_step(sc, refi(5e-4), run_at, 2e-3, quiet)
    assert s == pytest.approx(2.5e-4) and e <= 2e-3
    # never coarser than the sample period
    assert _matched_step(sc, refi(1e-3), run_at, 10.0, quiet)[0] == pytest.approx(4e-3)


def test_compare_fails_loudly_on_a_diverged_reference(tmp_path, capsys):
    # closed-loop-slew controlled at 100 Hz: with every mode in the loop (the reference) the
    # sampled loop is unstable; the reference's flexible motion grows until Newton fails
    out = tmp_path / "rep"
    rc = main(["compare", f"{LIB}/closed-loop-slew.toml", "--variant", "ci", "--set", "solver.step=0.01",
               "--set", "reference.step=2.5e-3", "--out", str(out), "-q"])
    assert rc == 3
    printed = capsys.readouterr().out
    assert "FAILED" in printed and "speedup" not in printed
    report = (out / "report.md").read_text()
    assert report.startswith("# FAILED")
    assert "reference at step 0.0025 s failed" in report and "not a small flexible rotation" in report
    # with sadacs' own diagnosis (every mode in the sampled loop), and not retried at finer steps
    assert "sadacs: truncation hides an instability" in report and "0.00125 s" not in report
    assert not (out / "speedup.csv").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["failed"] and s["speed"] == []


def test_a_cached_reference_is_labelled_cached(tmp_path, capsys):
    args = ["reference", f"{LIB}/hub-plate.toml", "--variant", "ci", "--set", "solver.duration=0.5",
            "--cache-dir", str(tmp_path / "cache"), "-q"]
    assert main(args + ["-o", str(tmp_path / "a.csv")]) == 0
    first = capsys.readouterr().err
    assert main(args + ["-o", str(tmp_path / "b.csv")]) == 0
    second = capsys.readouterr().err
    assert "result cache" not in first and "from the result cache (not run now" in second


def test_closed_loop_slew_headline_is_not_from_rounding_noise():
    """The boom tip's 'deflection' (4e-12 m) and the hinge's flexible part (2e-7 rad, the size of
    the reference's ZOH lag) once decided this scene's headline; now they are no signal."""
    from comparisons.compare import early_window, rigid_response
    from comparisons.metrics import scene_size
    from reference.exudyn_run import run_reference
    from sadacs.scenario import load_scenario
    from sadacs.simulate import Simulator

    from comparisons.metrics import compare_tables, headline, no_signal
    sc = load_scenario(f"{LIB}/closed-loop-slew.toml", [], "ci")
    sim = Simulator(sc)
    fast = sim.run(progress=False).to_frame()
    ref = run_reference(sc).result.to_frame()
    rows = compare_tables(fast, ref, early_window(sc), rigid_df=rigid_response(sc)[0], size=scene_size(sim.system))
    value, col, metric = headline(rows)
    assert col == "sensor.array.tip.disp.z" and metric == "flex_nrms"
    assert value < 1e-3                                   # measured 3.4e-5
    silent = no_signal(rows)
    assert {"sensor.boom.tip.disp.y", "hinge.drive.angle1", "sensor.bus.star_tracker.rot.y"} <= set(silent)


def test_outputs_are_checked_before_any_work(tmp_path, capsys):
    sc = f"{LIB}/hub-plate.toml"
    common = ["--variant", "ci", "--set", "solver.duration=0.1"]
    assert main(["simulate", sc, *common, "-o", str(tmp_path / "x.txt")]) == 2
    assert "must end in .csv or .parquet" in capsys.readouterr().err
    assert main(["simulate", sc, *common, "-o", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    out = tmp_path / "new" / "run.csv"
    assert main(["simulate", sc, *common, "-q", "-o", str(out), "--log", str(tmp_path / "log.json")]) == 0
    assert out.exists() and json.loads((tmp_path / "log.json").read_text())["counters"]["steps"] == 20
    assert main(["simulate", sc, *common, "-q", "-o", str(out)]) == 2          # no silent overwrite
    assert "exists; pass --force" in capsys.readouterr().err
    assert main(["simulate", sc, *common, "-q", "-o", str(out), "--force"]) == 0
    assert main(["simulate", sc, *common, "-q", "-o", str(out), "--force", "--log", sc]) == 2
    assert "--log" in capsys.readouterr().err
    # a scenario name is not a path: the default report folder stays under runs/
    from comparisons.compare import default_folder
    for name in ("../../escape", "/etc/x", "a/../../b", "..", ""):
        f = default_folder(name)
        assert f.parent == Path("runs") and ".." not in f.parts and "/" not in f.name, (name, f)


def test_a_report_interrupted_while_rewritten_claims_nothing(hub_plate, tmp_path, monkeypatch, capsys):
    """Ctrl-C while a finished report folder is rewritten (here: while its figures are drawn)
    leaves no report.md or summary.json: an interrupted folder had the old report beside new
    tables (18.7x in speedup.csv, 23.2x in the speedup.md beside it). Exit 130, no traceback."""
    import shutil

    import comparisons.compare as cmp
    folder = tmp_path / "hp"
    shutil.copytree(hub_plate[0], folder)
    assert (folder / "report.md").exists()

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(cmp, "_figures", interrupted)
    assert main(["compare", f"{LIB}/hub-plate.toml", "--variant", "ci", "--out", str(folder), "-q",
                 "--repeats", "1"]) == 130
    assert "Traceback" not in capsys.readouterr().err
    assert not (folder / "report.md").exists() and not (folder / "summary.json").exists()


def test_a_scene_that_does_not_move_measures_nothing(tmp_path):
    """No output has signal: the report says nothing was measured and claims no error (it read
    "0 (nrms, ``)", "converged", with speedups), no speedup files are written, and the command
    line says so."""
    s = compare_scenario("tests/data/still_beam.toml", tmp_path, repeats=1, progress=lambda m: None)
    assert not s["failed"] and s["nothing_measured"]
    assert s["headline"]["value"] is None and s["speed"] == []
    assert not (tmp_path / "speedup.csv").exists() and not (tmp_path / "speedup.md").exists()
    assert "Nothing was measured" in (tmp_path / "report.md").read_text()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["compare", "tests/data/still_beam.toml", "--out", str(tmp_path / "cli"), "--repeats", "1",
                     "-q"]) == 0
    assert "Nothing was measured" in buf.getvalue()


def test_a_spin_up_compare_says_why_it_has_no_speedup(tmp_path):
    """The spin-up truth is the geometrically exact beam, not Exudyn: no speed ratio is computed,
    and the report and the command line say so (the line ended in a bare "speedup ")."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["compare", f"{LIB}/spin-up-beam.toml", "--variant", "ci", "--out", str(tmp_path), "--repeats",
                     "1", "-q"]) == 0
    assert "no speedup (see the report)" in buf.getvalue()
    report = (tmp_path / "report.md").read_text()
    assert "No speedup is reported" in report
    assert not (tmp_path / "speedup.csv").exists()
    # the ci run's 8 s end before the 15 s spin-up: its minima are not the published ones, and
    # the report says how far the root spun (it printed them as the W = 6 case's)
    assert "end before the 15 s spin-up does: the root reaches 3.4 rad/s, not W = 6" in report
    assert "sampled loop" not in report             # (the scene has none to blame)


def test_an_unconverged_truth_says_where_its_refinement_stopped():
    """The first three reference steps always run, so a truth may lie below ``reference.min_step``:
    the report had said "refinement stopped at reference.min_step = 0.0005 s" of a truth run at
    0.00025 s. Now it names the step where it stopped, and why."""
    from types import SimpleNamespace

    from comparisons.compare import convergence_sentence
    sc = SimpleNamespace(reference=SimpleNamespace(min_step=5e-4))
    below = SimpleNamespace(converged=False, steps=[1e-3, 5e-4, 2.5e-4], ref_error=0.02)
    text = convergence_sentence(below, sc)
    assert "already end below reference.min_step = 0.0005 s, at 0.00025 s" in text and "0.02" in text
    above = SimpleNamespace(converged=False, steps=[4e-3, 2e-3, 1e-3, 5e-4], ref_error=0.02)
    assert "stopped at 0.0005 s, where the next halving would pass reference.min_step" in convergence_sentence(above, sc)
    assert convergence_sentence(SimpleNamespace(converged=True), sc).startswith("converged")
