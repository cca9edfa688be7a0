"""sadacs.stability: the sampled closed loop with the retained modes against all system modes."""
import json
import subprocess
import sys

import numpy as np
import pytest

from sadacs.scenario import load_scenario
from sadacs.stability import _sampled_radius, check_sampled_loop

CLS = "comparisons/scenarios/closed-loop-slew.toml"


class _Plant:
    """A linear model in the form the check reads (A, B, C, D)."""
    def __init__(self, A, B, C, D):
        self.A, self.B, self.C, self.D = (np.asarray(x, float) for x in (A, B, C, D))


@pytest.mark.parametrize("kp, kd", [(200.0, 50.0), (2e4, 150.0), (5e4, 1200.0)])
def test_sampled_pd_on_a_rigid_inertia_matches_the_characteristic_polynomial(kp, kd):
    """J theta'' = u, u_k = -kp theta_k - kd theta_dot_k held over h: the closed loop's
    characteristic polynomial is z^2 + a1 z + a0 with a1 = kp h^2/(2J) + kd h/J - 2,
    a0 = 1 + kp h^2/(2J) - kd h/J (ZOH of the double integrator)."""
    J, h = 50.0, 0.01
    plant = _Plant([[0, 1], [0, 0]], [[0], [1 / J]], np.eye(2), np.zeros((2, 1)))
    st = _sampled_radius(plant, np.array([[kp, kd]]), h)
    a1 = kp * h * h / (2 * J) + kd * h / J - 2
    a0 = 1 + kp * h * h / (2 * J) - kd * h / J
    roots = np.roots([1, a1, a0])
    # the augmented state [x; u_prev] adds one eigenvalue at 0 (no feedthrough)
    assert st.rho == pytest.approx(max(np.abs(roots).max(), 0.0), rel=1e-10)
    jury = abs(a0) < 1 and 1 + a1 + a0 > 0 and 1 - a1 + a0 > 0
    assert st.stable == jury


def test_truncation_hiding_a_sampled_instability_is_flagged():
    """closed-loop-slew with control at 100 Hz: with a 20 Hz cutoff the truncated loop is stable,
    with every mode it is not (the array's modes near the 50 Hz Nyquist frequency); at its own
    500 Hz both are stable."""
    sc = load_scenario(CLS, variant="ci", overrides=["solver.step=0.01", "solver.cutoff_hz=20"])
    chk = check_sampled_loop(sc)
    assert chk.hidden and chk.retained.stable and not chk.complete.stable
    assert chk.complete.modes > chk.retained.modes
    assert "truncation hides an instability" in chk.message()
    ok = check_sampled_loop(load_scenario(CLS, variant="ci"))
    assert not ok.hidden and ok.retained.stable and ok.complete.stable
    # no sampled controller, nothing to check
    assert check_sampled_loop(load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci")) is None


def test_simulate_warns_and_logs_the_hidden_instability(tmp_path):
    out, log = tmp_path / "o.csv", tmp_path / "o.json"
    r = subprocess.run([sys.executable, "-m", "sadacs.cli", "simulate", CLS, "--variant", "ci",
                        "--set", "solver.step=0.01", "--set", "solver.cutoff_hz=20",
                        "--set", "solver.duration=0.5", "-o", str(out), "--log", str(log)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "warning" in r.stderr and "truncation hides an instability" in r.stderr
    assert json.loads(log.read_text())["sampled_loop"]["hidden_instability"] is True
