"""The measuring stick: flexible-part metrics, the noise floor, headlines, run health and the
reference's error bar by step refinement, on signals whose answers are known in closed form."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from comparisons.convergence import estimate
from comparisons.health import check_run
from comparisons.metrics import compare_tables, headline, measured, no_signal

T = np.linspace(0.0, 10.0, 1001)


def frame(**cols):
    df = pd.DataFrame(cols)
    df.insert(0, "t", T)
    return df


def slew(t):
    return 1.0 - np.cos(np.pi * t / 10.0)              # a 2 rad rigid slew


def flex(t, amp=2e-3):
    return amp * np.sin(2 * np.pi * 1.3 * t) * np.exp(-0.1 * t)


def test_flexible_part_metrics_see_a_missing_flexible_solution():
    rigid = frame(**{"hinge.h.angle1": slew(T)})
    truth = frame(**{"hinge.h.angle1": slew(T) + flex(T)})
    no_flex = rigid.copy()
    (r,) = compare_tables(no_flex, truth, 1.0, rigid_df=rigid)
    f = flex(T)
    S_f = np.max(np.abs(f - f[0]))
    # the total metric hides it (normalised by the 2 rad slew) ...
    assert r["nrms"] == pytest.approx(np.sqrt(np.mean(f ** 2)) / np.max(np.abs(truth["hinge.h.angle1"] - 0)), rel=1e-12)
    assert r["nrms"] < 1e-3
    # ... the flexible-part metric is the flexible motion itself: RMS(f) / max |f - f0|
    assert r["flex_nrms"] == pytest.approx(np.sqrt(np.mean(f ** 2)) / S_f, rel=1e-12)
    assert r["flex_nrms"] > 0.3 and r["flex_peak"] == pytest.approx(np.max(np.abs(f)) / S_f)
    # a run with 1 % of the flexible part wrong scores 1 % of its own RMS ratio
    good = frame(**{"hinge.h.angle1": slew(T) + 0.99 * f})
    (g,) = compare_tables(good, truth, 1.0, rigid_df=rigid)
    assert g["flex_nrms"] == pytest.approx(0.01 * r["flex_nrms"], rel=1e-9)


def test_noise_floor_marks_rounding_channels_and_keeps_them_out_of_the_headline():
    rigid = frame(**{"hinge.h.angle1": slew(T), "sensor.b.s.disp.x": 0 * T, "sensor.b.s.disp.y": 0 * T,
                     "sensor.b.s.disp.z": 0 * T, "sensor.c.s.disp.x": 0 * T, "sensor.c.s.disp.y": 0 * T,
                     "sensor.c.s.disp.z": 0 * T})
    truth = rigid.copy()
    truth["hinge.h.angle1"] += flex(T)
    truth["sensor.b.s.disp.z"] = flex(T, 0.01)          # a real 1 cm tip deflection
    truth["sensor.c.s.disp.y"] = flex(T, 3e-12)         # rounding noise of another sensor
    run = truth.copy()
    run["hinge.h.angle1"] = slew(T) + 0.95 * flex(T)
    run["sensor.b.s.disp.z"] = 0.98 * flex(T, 0.01)
    run["sensor.c.s.disp.y"] = -flex(T, 3e-12)          # 200 % "error" on noise
    rows = compare_tables(run, truth, 1.0, rigid_df=rigid, size=3.0)
    by = {r["column"]: r for r in rows}
    assert by["sensor.c.s.disp.y"]["flex_nrms"] > 0.5
    assert not by["sensor.c.s.disp.y"]["flex_signal"] and not by["sensor.c.s.disp.y"]["signal"]
    assert by["sensor.b.s.disp.z"]["flex_signal"] and by["hinge.h.angle1"]["flex_signal"]
    value, col, metric = headline(rows)
    assert col == "hinge.h.angle1" and metric == "flex_nrms"
    assert value == pytest.approx(by["hinge.h.angle1"]["flex_nrms"])
    assert "sensor.c.s.disp.y" in no_signal(rows)
    assert all(r["column"] != "sensor.c.s.disp.y" for r in measured(rows))
    # without the scene size, the 1 cm deflection sets the length scale: noise still below 1e-6 of it
    assert not {r["column"]: r for r in compare_tables(run, truth, 1.0, rigid_df=rigid)}["sensor.c.s.disp.y"]["signal"]


def test_a_scene_that_only_translates_has_no_rotation_signal():
    """A force through the hub: the tip deflects 1 mm, the hub's rotation is rounding (3e-14 rad)
    and nothing else rotates. The angle scale is at least the rotation the deflection makes over
    the structure (1e-3 m / 1.5 m), so the rounding is no signal; it was the scene's whole angle
    scale, read as signal, and headlined at 0.69."""
    rigid = frame(**{"sensor.w.tip.disp.z": 0 * T, "sensor.hub.c.rot.x": 0 * T, "sensor.hub.c.rot.y": 0 * T,
                     "sensor.hub.c.rot.z": 0 * T, "body.hub.rate.x": 0 * T})
    truth = rigid.copy()
    truth["sensor.w.tip.disp.z"] = flex(T, 1e-3)
    truth["sensor.hub.c.rot.y"] = flex(T, 3e-14)
    truth["body.hub.rate.x"] = flex(T, 5e-14)
    run = truth.copy()
    run["sensor.w.tip.disp.z"] = 0.99 * flex(T, 1e-3)
    run["sensor.hub.c.rot.y"] = -flex(T, 3e-14)
    run["body.hub.rate.x"] = 0 * T
    by = {r["column"]: r for r in compare_tables(run, truth, 1.0, rigid_df=rigid, size=1.5)}
    assert not by["sensor.hub.c.rot.y"]["signal"] and not by["sensor.hub.c.rot.y"]["flex_signal"]
    assert not by["body.hub.rate.x"]["signal"]
    assert by["sensor.w.tip.disp.z"]["flex_signal"]
    value, col, _ = headline(list(by.values()))
    assert col == "sensor.w.tip.disp.z" and value == pytest.approx(by["sensor.w.tip.disp.z"]["flex_nrms"])
    # a real rotation of the same scene, 1e-4 rad, stays signal
    truth["sensor.hub.c.rot.y"] = flex(T, 1e-4)
    by = {r["column"]: r for r in compare_tables(run, truth, 1.0, rigid_df=rigid, size=1.5)}
    assert by["sensor.hub.c.rot.y"]["signal"]


def test_body_channels_and_rigid_columns_have_no_flexible_part_to_compare():
    rigid = frame(**{"body.b.rate.x": 0 * T + 0.1, "body.b.rate.y": 0 * T, "body.b.rate.z": 0 * T,
                     "hinge.h.rigid1": slew(T)})
    truth = rigid.copy()
    truth["body.b.rate.y"] = flex(T, 1e-3)
    truth["hinge.h.rigid1"] = slew(T) + flex(T)          # the reference writes the total there
    rows = {r["column"]: r for r in compare_tables(rigid, truth, 1.0, rigid_df=rigid)}
    assert not rows["body.b.rate.y"]["flex_signal"] and rows["body.b.rate.y"]["signal"]
    assert not rows["hinge.h.rigid1"]["comparable"]
    assert headline(list(rows.values()))[1] == "body.b.rate.y"     # total nrms, the rigid scene fallback
    assert headline(list(rows.values()))[2] == "nrms"


def test_richardson_error_bar_of_a_second_order_sequence():
    rigid = frame(**{"hinge.h.angle1": slew(T)})
    exact = slew(T) + flex(T)
    g = np.cos(3.0 * T)                                    # the leading error term's shape
    h = 1e-3

    def run(k):
        return frame(**{"hinge.h.angle1": exact + 50.0 * (h / 2 ** k) ** 2 * g * 1e-3})
    est, rows = estimate(run(0), run(1), run(2), rigid, 1.0)
    e_true = compare_tables(run(2), frame(**{"hinge.h.angle1": exact}), 1.0, rigid_df=rigid)[0]["flex_nrms"]
    e, p, asym = est["hinge.h.angle1"]
    assert p == pytest.approx(2.0, abs=1e-9) and asym
    assert e == pytest.approx(e_true, rel=1e-6)
    # a first-order sequence is caught as first order, and its bar is not shrunk by a clamp
    est1, _ = estimate(*[frame(**{"hinge.h.angle1": exact + 1e-4 * (h / 2 ** k) * 1e3 * g}) for k in range(3)],
                       rigid, 1.0)
    assert est1["hinge.h.angle1"][1] == pytest.approx(1.0, abs=1e-9)
    # a sequence that does not converge gets the conservative bar and is flagged
    rng = np.random.default_rng(0)
    est2, _ = estimate(*[frame(**{"hinge.h.angle1": exact + 1e-4 * rng.standard_normal(len(T))}) for _ in range(3)],
                       rigid, 1.0)
    assert not est2["hinge.h.angle1"][2]


class _Comp:
    def __init__(self, rigid=False):
        self.rigid = rigid
        self.name = "plate"
        self.interface_points = np.array([[0.0, 0, 0]])
        self.sensor_points = np.array([[2.0, 0, 0]])
        self.com = np.array([1.0, 0, 0])
        self.inertia = np.diag([0.1, 7.0, 7.0])
        self.mass = 20.0
        self.size = 2.0           # as ReducedComponent.size: twice the tip's distance from the com


class _System:
    comps = (_Comp(True), _Comp())

    def body_index(self, name):
        return {"hub": 0, "panel": 1}[name]


class _Sc:
    class solver:
        duration = 10.0
        step = 0.01


def test_health_checks_name_time_channel_and_cause():
    ok = frame(**{"sensor.panel.tip.disp.x": 0 * T, "sensor.panel.tip.disp.y": 0 * T,
                  "sensor.panel.tip.disp.z": flex(T, 0.01)})
    assert check_run(ok, _Sc, _System()) == []
    blown = ok.copy()
    blown["sensor.panel.tip.disp.z"] = 1e-3 * np.exp(T)          # 22 m at 10 s on a 2 m plate
    (cause,) = check_run(blown, _Sc, _System(), label="reference")
    assert "sensor.panel.tip.disp" in cause and "2 m size of component 'plate'" in cause and "diverged" in cause
    assert "from t = 5.3" in cause
    short = ok.iloc[:500]
    assert "stopped early" in check_run(short, _Sc, _System())[0]
    nan = ok.copy()
    nan.loc[700, "sensor.panel.tip.disp.z"] = np.nan
    assert "non-finite value in sensor.panel.tip.disp.z at t = 7" in check_run(nan, _Sc, _System())[0]
    rigid = frame(**{"hinge.h.angle1": slew(T)})
    spun = frame(**{"hinge.h.angle1": slew(T) + 0.5 * np.sin(T)})
    assert "not a small flexible rotation" in check_run(spun, _Sc, None, rigid)[0]


def test_a_rigid_scene_gets_its_error_bar_in_the_total_motion_metric():
    """A scene without flexible signal: its headline is the total ``nrms`` and so is the truth's
    error bar. Its flexible parts (reference minus the rigid-only response) are rounding-level,
    and a bar in their units measured noise over noise: 0.8 at every step of a rigid chain, so the
    refinement ran to ``reference.min_step`` and called the truth unconverged."""
    from types import SimpleNamespace

    from comparisons.convergence import refine

    rigid = frame(**{"hinge.h.angle1": slew(T)})
    g = np.cos(3.0 * T)
    rng = np.random.default_rng(1)

    def run_at(h):
        y = slew(T) + 2e-3 * h ** 2 * g + 1e-12 * rng.standard_normal(len(T))   # second order, tiny
        return SimpleNamespace(step=h, wall_s=0.0, counters={},
                               result=SimpleNamespace(to_frame=lambda y=y: frame(**{"hinge.h.angle1": y})))

    sc = SimpleNamespace(reference=SimpleNamespace(step=1e-2, min_step=1e-6), solver=SimpleNamespace(step=1e-2))
    ref = refine(sc, run_at, rigid, 1.0, fast_error=lambda truth: 1e-6)
    rows = compare_tables(run_at(1e-2 / 4).result.to_frame(), rigid, 1.0, rigid_df=rigid)
    assert not measured(rows, True)                       # no flexible signal anywhere
    # the bar is the finest run's total error: 2e-3 (h/4)^2 rms(g) over the 2 rad slew, Richardson
    e_true = 2e-3 * (1e-2 / 4) ** 2 * np.sqrt(np.mean(g ** 2)) / 2.0
    assert ref.ref_error == pytest.approx(e_true, rel=1e-2)
    assert ref.converged and len(ref.steps) == 3 and ref.metric == "nrms"


def test_a_scene_without_flexible_bodies_has_no_flexible_signal():
    """The rigid-only response of a scene without flexible bodies is marked so (``attrs``): the
    truth's difference to it is then the reference's own step error, not a flexible part, and no
    row may read it as flexible signal (a rigid chain's coarse reference steps did, and the
    refinement measured its error bar in those units: 0.56 down to 3e-5 s steps)."""
    rigid = frame(**{"hinge.h.angle1": slew(T)})
    truth = frame(**{"hinge.h.angle1": slew(T) + 1e-3 * np.sin(T)})     # well above the noise floor
    (r,) = compare_tables(truth, truth, 1.0, rigid_df=rigid)
    assert r["flex_signal"] and r["own_flex_signal"]                    # unmarked: read as flexible
    rigid.attrs["flexible"] = False
    (r,) = compare_tables(truth, truth, 1.0, rigid_df=rigid)
    assert not r["flex_signal"] and not r["own_flex_signal"] and r["signal"]
    assert headline([r])[2] == "nrms"


def test_rotation_channels_are_made_continuous_past_half_a_turn():
    """A hub spinning at 5 rad/s about z: its rotation vector wraps from +pi to -pi, its
    quaternion (w >= 0) flips sign. Made continuous, the rotation vector is the spin angle
    itself, and two tables of one motion (one 0.045 rad ahead) differ by 0.045, not 2 pi."""
    from comparisons.metrics import continuous_rotations
    t = np.linspace(0.0, 3.0, 301)
    cols = ["sensor.hub.c.rot.x", "sensor.hub.c.rot.y", "sensor.hub.c.rot.z",
            "body.hub.attitude.w", "body.hub.attitude.x", "body.hub.attitude.y", "body.hub.attitude.z"]

    def table(angle):
        wrapped = np.mod(angle + np.pi, 2 * np.pi) - np.pi
        q = np.stack([np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)], axis=1)
        q *= np.where(q[:, :1] < 0, -1.0, 1.0)
        return np.column_stack([0 * t, 0 * t, wrapped, q])

    A = continuous_rotations(cols, table(5.0 * t))
    B = continuous_rotations(cols, table(5.0 * t + 0.045))
    assert np.allclose(A[:, 2], 5.0 * t, atol=1e-12)
    assert np.abs(A - B).max() < 0.046
    assert np.abs(table(5.0 * t) - table(5.0 * t + 0.045)).max() > 6.0      # as they were
    # a table that never wraps is unchanged
    small = table(0.3 * t)
    assert np.array_equal(continuous_rotations(cols, small), small)


def test_a_spinning_sensors_flexible_rotation_is_its_relative_rotation():
    """A sensor on a hub spinning 3 turns in 10 s: its rotation vector wraps at pi and, near whole turns,
    a run lagging the rigid-only response by 0.02 rad wraps two samples later (its components
    then differ by 2 pi). A 0.01 rad tilt with that lag is a 0.022 rad flexible rotation (no
    cause); a 0.5 rad tilt is refused."""
    t = T
    ang = 0.6 * np.pi * t                      # 3 turns in the 10 s run

    def table(tilt, lag=0.0):
        # R = Rz(ang - lag) Rx(tilt) as a rotation vector, via the quaternion
        a = ang - lag
        cz, sz, cx, sx = np.cos(a / 2), np.sin(a / 2), np.cos(tilt / 2), np.sin(tilt / 2)
        q = np.stack([cz * cx, cz * sx, sz * sx, sz * cx], axis=1)
        q *= np.where(q[:, :1] < 0, -1.0, 1.0)
        th = 2 * np.arccos(np.clip(q[:, 0], -1, 1))
        k = np.where(th > 1e-12, th / np.maximum(np.sin(th / 2), 1e-300), 2.0)
        P = q[:, 1:] * k[:, None]
        return frame(**{f"sensor.hub.c.rot.{a}": P[:, i] for i, a in enumerate("xyz")})

    rigid = table(0.0)
    assert check_run(table(0.01, lag=0.02), _Sc, None, rigid) == []       # wraps 2 samples later
    assert "not a small flexible rotation" in check_run(table(0.5), _Sc, None, rigid)[0]


def test_a_reference_that_fails_at_its_coarse_start_is_refined_from_finer_steps():
    """The reference diverges at steps above 3e-3 (a stiff loop at the generalised-alpha step)
    and converges second order below: the refinement starts at the first step it survives, lists
    the failed ones, and its error bar is that of the runs it has; with no retries, or where the
    refinement would have to go below reference.min_step, the failure stands."""
    from types import SimpleNamespace

    from comparisons.convergence import RunFailed, refine

    rigid = frame(**{"hinge.h.angle1": slew(T)})
    g = np.cos(3.0 * T)

    def run_at(h):
        if h > 3e-3:
            raise RunFailed([f"reference at step {h:.4g} s failed: Newton did not converge"])
        y = slew(T) + 1e-2 * np.sin(T) + 2e-3 * h ** 2 * g
        return SimpleNamespace(step=h, wall_s=0.0, counters={},
                               result=SimpleNamespace(to_frame=lambda y=y: frame(**{"hinge.h.angle1": y})))

    sc = SimpleNamespace(reference=SimpleNamespace(step=1e-2, min_step=1e-6), solver=SimpleNamespace(step=1e-2))
    ref = refine(sc, run_at, rigid, 1.0, fast_error=lambda truth: 1e-2)
    assert ref.steps[:3] == [2.5e-3, 1.25e-3, 6.25e-4]
    failed = [e for e in ref.log if "failed" in e]
    assert [e["step"] for e in failed] == [1e-2, 5e-3] and "Newton" in failed[0]["failed"]
    assert ref.converged and set(ref.errors) == set(ref.steps)
    with pytest.raises(RunFailed):
        refine(sc, run_at, rigid, 1.0, fast_error=lambda truth: 1e-2, start_retries=0)
    tight = SimpleNamespace(reference=SimpleNamespace(step=1e-2, min_step=1e-3), solver=sc.solver)
    with pytest.raises(RunFailed) as e:            # 2.5e-3 / 4 would be below min_step
        refine(tight, run_at, rigid, 1.0, fast_error=lambda truth: 1e-2)
    assert len(e.value.causes) == 2                # both failed starts are named
    # a failure no smaller step can cure (a model that cannot be built) is not retried
    calls = []

    def broken(h):
        calls.append(h)
        raise RunFailed([f"reference at step {h:.4g} s failed: the merged model has a mechanism"],
                        step_dependent=False)
    with pytest.raises(RunFailed):
        refine(sc, broken, rigid, 1.0, fast_error=lambda truth: 1e-2)
    assert calls == [1e-2]
