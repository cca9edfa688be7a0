"""Runs that leave their physics stop loudly (exit code 3), name the time, the place and the most
likely cause with the setting that addresses it, and keep the table and log up to that point,
marked incomplete."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from comparisons.cli import main
from sadacs.scenario import load_scenario
from sadacs.simulate import SimulationFailed, Simulator

HUB = "comparisons/scenarios/hub-plate.toml"
CLS = "comparisons/scenarios/closed-loop-slew.toml"


def run_cli(tmp_path, scenario, *sets):
    out = tmp_path / "run.csv"
    args = ["simulate", scenario, "--variant", "ci", "-q", "-o", str(out)]
    for s in sets:
        args += ["--set", s]
    return main(args), out


def test_gimbal_lock_stops_the_run_and_keeps_the_partial_table(tmp_path, capsys):
    # three free axes of a 123 gimbal, torqued past 90 deg about the middle axis
    rc, out = run_cli(tmp_path, HUB, "hinges.shoulder.free=[true,true,true]", "loads.0.profile.peak=100")
    assert rc == 3
    err = capsys.readouterr().err
    assert "hinge 'shoulder'" in err and "gimbal lock approached" in err and "sequence 123" in err
    assert "Traceback" not in err and not out.exists()
    part = pd.read_csv(tmp_path / "run.incomplete.csv")
    log = json.loads((tmp_path / "run.incomplete.json").read_text())
    assert log["complete"] is False and log["failure"]["where"] == "hinge 'shoulder'"
    t_fail = log["failure"]["time"]
    assert part["t"].iloc[-1] == pytest.approx(t_fail) and 0.5 < t_fail < 1.5
    # the middle angle is within 3 deg of 90 where it stopped, and the table shows the approach
    th2 = part["hinge.shoulder.rigid2"].to_numpy()
    assert abs(abs(th2[-1]) - np.pi / 2) < np.radians(3.0) and np.all(np.diff(th2[-10:]) > 0)


def test_a_spring_beyond_the_rigid_step_names_rigid_substeps(tmp_path, capsys):
    rc, _ = run_cli(tmp_path, HUB, "hinges.shoulder.stiffness=[0,1e9,0]", "solver.duration=0.5")
    assert rc == 3
    err = capsys.readouterr().err
    assert "hinge 'shoulder' axis 2" in err and "solver.rigid_substeps >=" in err
    assert "Nyquist" not in err          # open loop: the sampled-control explanation does not apply
    # the setting it names is the one that works
    sc = load_scenario(HUB, ["hinges.shoulder.stiffness=[0,1e9,0]", "solver.duration=0.5",
                             "solver.rigid_substeps=200"], "ci")
    res = Simulator(sc).run(progress=False)
    assert np.all(np.isfinite(res.data)) and np.abs(res.column("hinge.shoulder.angle2")).max() < 1e-6


def test_truncation_hides_nothing_when_every_mode_runs_unstable(tmp_path):
    # closed-loop-slew controlled at 100 Hz with every mode retained: the sampled loop is unstable
    sc = load_scenario(CLS, ["solver.step=0.01", "solver.cutoff_hz=1e9"], "ci")
    with pytest.raises(SimulationFailed) as e:
        Simulator(sc).run(progress=False)
    f = e.value
    assert f.where == "sensor.array.tip.disp" and "Nyquist" in f.cause and "solver.cutoff_hz" in f.cause
    assert 0.5 < f.time < 5.0 and len(f.partial.t) == int(round(f.time / 0.01)) + 1
    # at the shipped 20 Hz cutoff the same loop runs to the end (issue 13 asks the monitor to say
    # that truncation hides the instability; not done yet)
    ok = Simulator(load_scenario(CLS, ["solver.step=0.01"], "ci")).run(progress=False)
    assert ok.t[-1] == pytest.approx(sc.solver.duration)


def test_momentum_monitor_catches_a_rigid_integration_that_leaks(monkeypatch):
    """hub-plate has only a gimbal torque (internal): the rigid tree's momentum is conserved, so
    an integrator that leaks angular momentum (here: a mutant RB step that adds 1e-7 rad/s to the
    root rate per step) is stopped, naming momentum; the real one runs through."""
    import sadacs.simulate as simmod
    sc = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci")
    res = Simulator(sc).run(progress=False)           # the real integrator: no stop
    assert res.counters["steps"] > 0
    real = simmod.rb.step_rk4

    def leaky(*a, **k):
        q, v = real(*a, **k)
        v = v.copy()
        v[5] += 1e-7
        return q, v

    monkeypatch.setattr(simmod.rb, "step_rk4", leaky)
    with pytest.raises(SimulationFailed, match="angular momentum drifted") as e:
        Simulator(sc).run(progress=False, loop="python")     # (the compiled loop: tests/test_loop.py)
    assert e.value.where == "rigid tree" and e.value.time < sc.solver.duration


def test_monitor_warns_outside_the_envelope_and_not_inside():
    """The spin-up beam at W = 8 rad/s (flexible-part error 8.4 % against the geometrically exact
    beam) turns its beam beyond the rate its first flexible frequency allows: a warning with the
    numbers; at W = 4 (2.8 %) and on paper-tree-slew the monitor stays silent."""
    from sadacs.simulate import ENVELOPE_RATE_RATIO
    spin = load_scenario("comparisons/scenarios/spin-up-beam.toml", variant="ci",
                         overrides=["controllers.spin.command.rate=8.0"])
    r = Simulator(spin).run(progress=False)
    env = r.counters["envelope"]
    assert env["rate_ratio"] > ENVELOPE_RATE_RATIO
    assert any("first flexible frequency" in w for w in r.warnings)
    w4 = load_scenario("comparisons/scenarios/spin-up-beam.toml", variant="ci",
                       overrides=["controllers.spin.command.rate=4.0"])
    assert Simulator(w4).run(progress=False).warnings == []
    quiet = Simulator(load_scenario("comparisons/scenarios/paper-tree-slew.toml", variant="ci")).run(progress=False)
    assert quiet.warnings == [] and quiet.counters["envelope"]["rate_ratio"] < 0.1 * ENVELOPE_RATE_RATIO


SPIN_BEAM = """
name = "spin-beam"
[materials.al]
E = 70e9
nu = 0.33
rho = 2700.0
[components.hubc]
shape = "rigid"
mass = 1000.0
com = [0.0, 0.0, 0.0]
inertia = [[1e4, 0, 0], [0, 1e4, 0], [0, 0, 1e4]]
interfaces.port = { point = [0.5, 0.0, 0.0] }
[components.beamc]
shape = "box"
size = [1.0, 0.02, 0.02]
corner = [0.0, -0.01, -0.01]
divisions = [6, 1, 1]
element = "hex27"
material = "al"
fixed_interface_modes = 4
interfaces.root = { face = "x-" }
sensors.tip = { point = [1.0, 0.0, 0.0] }
[[bodies]]
name = "hub"
component = "hubc"
angular_velocity = [0.0, 0.0, 25.0]
[[bodies]]
name = "beam"
component = "beamc"
[[hinges]]
name = "root"
inboard = "hub.port"
outboard = "beam.root"
sequence = "123"
free = [false, false, false]
[[loads]]
name = "kick"
kind = "body_force"
body = "beam"
sensor = "tip"
vector = [0.0, 1.0, 0.0]
profile = { kind = "pulse", peak = 2.0, start = 0.0, duration = 0.005 }
[outputs]
channels = ["sensor.beam.tip.disp"]
[solver]
duration = 2.0
step = 0.001
"""


@pytest.mark.parametrize("loop", ["compiled", "python"])
def test_a_free_vibration_on_a_spinning_hub_warns_of_its_phase_drift(tmp_path, loop):
    """A beam on a hub spinning at 25 rad/s (0.24 x its first frequency: no rate warning), kicked
    in the spin plane, vibrates freely: the missing centrifugal softening makes its phase drift
    by int Omega^2 dt / (2 omega_1) (against Exudyn's floating frame: a flexible-part error of 0.91
    after 2 s, which no warning flagged). The indicator is that integral here, the vibration share
    being 1 once the kick is over (the beam's locked hinge: the body rate is the hub's); the run
    warns with it. Unspun, the same beam reads ~0 and stays silent."""
    from sadacs.simulate import ENVELOPE_RATE_RATIO, ENVELOPE_SPIN_PHASE
    f = tmp_path / "spin.toml"
    f.write_text(SPIN_BEAM)
    r = Simulator(load_scenario(f)).run(progress=False, loop=loop)
    env = r.counters["envelope"]
    w1 = 2 * np.pi * env["first_flexible_hz"]
    assert env["rate_ratio"] == pytest.approx(25.0 / w1) and env["rate_ratio"] < ENVELOPE_RATE_RATIO
    assert env["spin_phase_rad"] == pytest.approx(25.0 ** 2 * (2.0 - 0.005) / (2 * w1), rel=2e-3)
    assert env["spin_phase_rad"] > ENVELOPE_SPIN_PHASE
    assert len(r.warnings) == 1 and "centrifugal softening" in r.warnings[0]
    still = Simulator(load_scenario(f, ["bodies.hub.angular_velocity=[0.0, 0.0, 0.0]"])).run(progress=False, loop=loop)
    # (the kick turns the free hub too: 1e-4 rad/s)
    assert still.counters["envelope"]["spin_phase_rad"] < 1e-9 and still.warnings == []


def test_a_run_that_fails_beyond_the_envelope_says_so(tmp_path, capsys):
    """The spin-up beam at W = 10 rad/s stops on its elastic deflection (1 m, a tenth of the
    beam) at t = 6.6 s, past the rate where the method's missing stiffening matters: the
    failure names the envelope as well (it blamed only loads and steps) and the incomplete log
    keeps the warning and counters.envelope."""
    rc, out = run_cli(tmp_path, "comparisons/scenarios/spin-up-beam.toml", "controllers.spin.command.rate=10.0")
    assert rc == 3
    err = capsys.readouterr().err
    assert "elastic deflection" in err and "left the method's validity envelope" in err
    log = json.loads((tmp_path / "run.incomplete.json").read_text())
    assert log["warnings"] and log["counters"]["envelope"]["rate_ratio"] > 0.3


def test_mode_cache_wraps_angles_by_a_turn():
    """The merged model depends on the angles through rotations only: a configuration a turn
    away is a cache hit, not another eigensolution (9 turns cost 545 before)."""
    sc = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci")
    sim = Simulator(sc)
    a = sim.system.initial_angles().copy()
    a[0, 1] = 0.7
    fb = sim.flexible_at(a)
    n = sim.counters["eigensolutions"]
    b = a.copy()
    b[0, 1] += 2 * np.pi
    c = a.copy()
    c[0, 1] -= 4 * np.pi
    assert sim.flexible_at(b) is fb and sim.flexible_at(c) is fb
    assert sim.counters["eigensolutions"] == n


def test_energy_monitor_catches_an_integration_that_gains_energy(monkeypatch):
    """A passive scene (hub-plate spinning freely, no load, no controller) cannot gain energy: a
    mutant RB step that amplifies the velocities by 1e-3 per step is stopped, naming energy (its
    momentum check is defeated here by the mutant keeping the direction: energy is the witness)."""
    import sadacs.simulate as simmod
    sc = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci", overrides=[
        "loads=[]", "hinges.shoulder.rates=[0.0,0.5,0.0]"])
    assert Simulator(sc).run(progress=False).counters["steps"] > 0
    real = simmod.rb.step_rk4

    def pumping(*a, **k):
        q, v = real(*a, **k)
        return q, v * 1.001

    monkeypatch.setattr(simmod, "MOMENTUM_TOL", 1e9)          # let energy be the witness
    monkeypatch.setattr(simmod.rb, "step_rk4", pumping)
    with pytest.raises(SimulationFailed, match="rigid energy grew"):
        Simulator(sc).run(progress=False, loop="python")


def test_a_failed_reference_keeps_its_partial_table(tmp_path, capsys, monkeypatch):
    """``sadacs reference`` keeps what it computed, as ``simulate`` does: a run whose Newton
    iteration fails writes its table up to the last sample as ``OUT.incomplete.csv`` and exits 3
    (the message pointed at "the partial table", which no file held)."""
    import reference.exudyn_run as er
    from sadacs.results import SimulationResult

    t = np.linspace(0.0, 0.3, 4)
    partial = SimulationResult(t, ["hinge.shoulder.angle2"], np.c_[0.1 * t], {}, [])

    def failing(*a, **k):
        raise er.ReferenceFailed("hub-plate: Exudyn reference failed at step 0.001 s after t = 0.3 s "
                                 "(see the partial table)", partial)
    monkeypatch.setattr(er, "run_reference", failing)
    out = tmp_path / "ref.csv"
    rc = main(["reference", HUB, "--variant", "ci", "-q", "-o", str(out)])
    assert rc == 3 and not out.exists()
    err = capsys.readouterr().err
    assert "failed at step" in err and "INCOMPLETE reference" in err and "Traceback" not in err
    part = pd.read_csv(tmp_path / "ref.incomplete.csv")
    assert list(part.columns) == ["t", "hinge.shoulder.angle2"] and part["t"].iloc[-1] == pytest.approx(0.3)


def test_a_reference_outside_the_linear_elastic_model_fails(tmp_path, capsys):
    """``sadacs reference`` applies compare's physics check to what it writes: hub-plate pushed by
    1200 N m (60 x its load) bends its 2 m plate 0.7 m, which Exudyn integrates to the end; the
    table is written for inspection, the error names the sensor, the size and the time, and the
    run exits 3, as simulate's monitor makes it (it was a plain success); the scene's own load
    passes. The cause named is one the scene has: this one has no sampled loop and no spin."""
    out = tmp_path / "ref.csv"
    assert main(["reference", HUB, "--variant", "ci", "-q", "-o", str(out), "--cache-dir", "none",
                 "--set", "loads.0.profile.peak=1200"]) == 3
    err = capsys.readouterr().err
    assert out.exists() and "error:" in err and "sensor.panel.tip.disp" in err and "linear elastic" in err
    assert "FAILED" in err and "sampled loop" not in err and "spin" not in err
    assert main(["reference", HUB, "--variant", "ci", "-q", "-o", str(tmp_path / "ok.csv")]) == 0
    err = capsys.readouterr().err
    assert "warning:" not in err and "error:" not in err


def test_a_reference_spun_past_its_first_frequency_fails_naming_the_spin(tmp_path, capsys):
    """The Kane-Ryan-Banerjee beam spun up to 10 rad/s: the constant-stiffness floating frame
    diverges above the first clamped frequency (3.80 rad/s; the tip reached 105 m on the 10 m
    beam, exit 0, blaming a sampled loop the scene does not have). Now exit 3, the spin named."""
    out = tmp_path / "w10.csv"
    assert main(["reference", "comparisons/scenarios/spin-up-beam.toml", "--variant", "ci", "-q", "-o", str(out),
                 "--set", "controllers.spin.command.rate=10.0"]) == 3
    err = capsys.readouterr().err
    assert out.exists() and "sensor.beam.tip.disp" in err and "geometric stiffening" in err
    assert "sampled loop" not in err


def test_reference_step_option_reads_numbers_as_python_does(tmp_path, capsys):
    """``--step .001`` is a number (TOML would not read the text '.001': it was refused as a
    string without quotes, when the option was first passed through as text)."""
    assert main(["reference", HUB, "--variant", "ci", "-q", "-o", str(tmp_path / "r.csv"), "--step", ".001"]) == 0
    assert "step 0.001 s" in capsys.readouterr().err


@pytest.mark.parametrize("path, extra, cause", [
    ("comparisons/scenarios/closed-loop-slew.toml", [], "sampled loop"),
    (HUB, ["hinges.0.rates=[0.0, 3.0, 0.0]"], "spin past"),
    (HUB, [], None)], ids=["sampled-loop", "spin-by-a-hinge", "neither"])
def test_a_divergence_is_blamed_on_what_the_scene_has(path, extra, cause):
    """The physics check names among a divergence's causes only what the scene has: a sampled
    loop (an attitude_pd is always one), a spin, by any means (a body's initial rate, a hinge's
    rates, a spin-up command of any controller; a hinge's rates and an inverse-inertia spin-up
    were not seen)."""
    from comparisons.health import _divergence_causes
    text = _divergence_causes(load_scenario(path, extra, variant="ci"))
    for c in ("sampled loop", "spin past"):
        assert (c in text) == (c == cause), (path, extra, text)
    spin = load_scenario("comparisons/scenarios/spin-up-beam.toml", ['controllers.spin.kind="inverse_inertia"'],
                         variant="ci")
    assert "spin past" in _divergence_causes(spin)


@pytest.mark.parametrize("step, says", [("0", "positive finite"), ("-1", "positive finite"),
                                        ("inf", "positive finite"), ("0.01", "longer than solver.step"),
                                        ("abc", "--step")])
def test_reference_step_option_follows_the_file_rules(tmp_path, capsys, step, says):
    """``sadacs reference --step`` is ``reference.step`` on the command line and the file's rules
    apply (0 was a ZeroDivisionError traceback; -1, inf and a step longer than solver.step ran
    silently at solver.step)."""
    assert main(["reference", HUB, "--variant", "ci", "-q", "-o", str(tmp_path / "r.csv"), f"--step={step}"]) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err and not (tmp_path / "r.csv").exists()


def test_reference_auto_says_its_steps_and_whether_it_converged(tmp_path, capsys, monkeypatch):
    """``sadacs reference`` with ``step = "auto"`` lists the refinement (each step and the
    outputs' change) and says whether it converged; it printed only the final step."""
    from types import SimpleNamespace

    import reference.exudyn_run as er
    from sadacs.results import SimulationResult

    t = np.linspace(0.0, 0.3, 4)
    log = [{"step": 1.25e-3, "change": None}, {"step": 6.25e-4, "change": 4e-3}, {"step": 3.125e-4, "change": 8e-4}]
    run = SimpleNamespace(result=SimulationResult(t, ["hinge.shoulder.angle2"], np.c_[t], {}, []), step=3.125e-4,
                          wall_s=1.0, counters={"auto": log, "auto_converged": True, "auto_tolerance": 1e-3})
    monkeypatch.setattr(er, "run_reference", lambda *a, **k: run)
    import comparisons.health as health
    monkeypatch.setattr(health, "check_run", lambda *a, **k: [])      # (the stand-in table is 4 samples long)
    assert main(["reference", HUB, "--variant", "ci", "-q", "-o", str(tmp_path / "r.csv"),
                 "--set", 'reference.step="auto"']) == 0
    err = capsys.readouterr().err
    assert '"auto": 0.00125 s, 0.000625 s (change 0.004), 0.0003125 s (change 0.0008)' in err
    assert "tolerance 0.001, converged" in err


def test_two_writers_of_one_output_leave_one_whole_table(tmp_path):
    """Each writer writes its own temporary file and renames it over the output: two runs writing
    one output leave one of the two tables whole (they shared `OUT.part`: one crashed on the rename
    and the table left mixed both)."""
    import threading

    from sadacs.results import write_table
    out = tmp_path / "mix.csv"
    frames = [pd.DataFrame({"t": np.arange(20000.0), "a": np.full(20000, float(i))}) for i in range(2)]
    for _ in range(3):
        ths = [threading.Thread(target=write_table, args=(f, out)) for f in frames]
        for th in ths:
            th.start()
        for th in ths:
            th.join()
        got = pd.read_csv(out)
        assert any(np.array_equal(got.to_numpy(float), f.to_numpy(float)) for f in frames)
    assert not list(tmp_path.glob("*.part"))


def _ctrl_c_in_numba():
    """What a Ctrl-C raises when the signal handler runs while numba's dispatcher is in C: a
    SystemError caused by the KeyboardInterrupt (a sweep in CI exited 1 so, not 130)."""
    err = SystemError("CPUDispatcher(<function _euler_and_Pi>) returned a result with an exception set")
    err.__cause__ = KeyboardInterrupt()
    return err


@pytest.mark.parametrize("ctrl_c", [KeyboardInterrupt, _ctrl_c_in_numba], ids=["python", "inside-numba"])
def test_ctrl_c_keeps_the_samples_simulated_so_far(tmp_path, capsys, monkeypatch, ctrl_c):
    """Ctrl-C during `simulate` (here: a KeyboardInterrupt at the kernel's second segment, raised
    in Python or inside a compiled call) keeps the table up to the last recorded sample as
    OUT.incomplete.csv with its log, and exits 130 without a traceback (a run stopped at 42 % of
    200,000 steps kept nothing)."""
    calls = []
    original = Simulator._run_kernel

    def interrupted(self, *a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise ctrl_c()
        return original(self, *a, **k)
    monkeypatch.setattr(Simulator, "_run_kernel", interrupted)
    rc, out = run_cli(tmp_path, "comparisons/scenarios/paper-tree-slew.toml")
    assert rc == 130 and not out.exists()
    err = capsys.readouterr().err
    assert "INTERRUPTED" in err and "Traceback" not in err
    part = pd.read_csv(tmp_path / "run.incomplete.csv")
    log = json.loads((tmp_path / "run.incomplete.json").read_text())
    assert log["complete"] is False and log["interrupted"]["time"] == pytest.approx(part["t"].iloc[-1])
    assert 10 < len(part) < 1201 and np.all(np.isfinite(part.to_numpy()))


def test_an_output_folder_that_cannot_be_written_is_refused_before_the_run(tmp_path, capsys):
    """A folder that cannot take the output is refused with exit 2 before any work (a read-only
    folder was found after the whole run, as a PermissionError traceback with exit 1)."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc = main(["simulate", HUB, "--variant", "ci", "-q", "-o", str(blocker / "out.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot write in" in err and "Traceback" not in err
    rc = main(["compare", HUB, "--variant", "ci", "-q", "--out", str(blocker / "cmp")])
    assert rc == 2 and "cannot write in" in capsys.readouterr().err
