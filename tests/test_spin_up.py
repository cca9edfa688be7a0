"""Kane-Ryan-Banerjee spin-up: what the SADACS method gives, and why (REFERENCES.md).

The method's flexible equations have no Omega^2 terms at all (neither centrifugal softening
nor geometric stiffening), so its tip deflection is linear in the final rate W and equals the
'dropping all Omega^2 terms' value: about -0.63 m at W = 6 rad/s, where the geometrically
exact answer is -0.574 m. The report shows the three models side by side."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sadacs.scenario import load_scenario
from sadacs.simulate import simulate

SPIN = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "spin-up-beam.toml"


def min_tip(overrides=(), variant="ci"):
    r = simulate(load_scenario(SPIN, list(overrides), variant))
    d = r.column("sensor.beam.tip.disp.y")
    return float(d.min()), float(r.t[np.argmin(d)])


def test_spin_up_without_omega_squared_terms():
    dmin, t = min_tip()
    assert dmin == pytest.approx(-0.63, rel=0.02)
    assert 6.5 < t < 8.5
    # no Omega^2 terms: the response is linear in W
    d4, _ = min_tip(["controllers.spin.command.rate=4.0"])
    assert d4 / dmin == pytest.approx(4.0 / 6.0, rel=1e-3)


def test_root_follows_the_prescribed_angle():
    r = simulate(load_scenario(SPIN, [], "ci"))
    from sadacs.loads import command_value
    sc = load_scenario(SPIN, [], "ci")
    ang, _, _ = command_value(sc.controllers[0].command, r.t)
    err = np.max(np.abs(r.column("hinge.hub.angle3") - ang))
    assert err < 2e-3 * np.max(np.abs(ang))     # the stiff servo: tracking error ~ J theta'' / kp
