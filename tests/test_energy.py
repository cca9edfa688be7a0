"""Energy of a passive sprung gimbal through the RB/FB split: conserved, not lost at first order.

hub-plate (ci) with a 50 N m/rad spring on its free axis, an initial rate and no load or
damping: the total energy (rigid kinetic + spring energy of the rigid angle, modal energy with
the spring on the flexible angle inside the modes, and the cross term k theta_rigid y of the
spring) must stay put. The flexible part of the spring torque reaches the RB at its stage times
(the flexible angle extrapolated from t_k, its residual part with it); held at t_k it lagged by
h/2 and lost energy at first order in the step (3.7e-3 in 300 s at h = 10 ms, 1.8e-3 at 5 ms).
"""
import numpy as np
import pytest

from sadacs.scenario import load_scenario
from sadacs.simulate import Simulator


@pytest.mark.parametrize("h", [0.01, 0.005])
def test_total_energy_of_a_sprung_gimbal_is_conserved(h):
    sc = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci", overrides=[
        "hinges.shoulder.stiffness=[0.0, 50.0, 0.0]", "hinges.shoulder.rates=[0.0, 0.3, 0.0]", "loads=[]",
        "solver.duration=100.0", f"solver.step={h}", "solver.modal_damping=0.0", "solver.residual=false",
        'outputs.channels=["hinge.shoulder.angle2"]'])
    sim = Simulator(sc)
    E0 = sim.total_energy(sim.q0, sim.v0, np.zeros(sim.fb.r), np.zeros(sim.fb.r), sim.fb)
    sim.run(progress=False)
    f = sim.final_state
    drift = (sim.total_energy(f["q"], f["v"], f["eta"], f["etad"], f["fb"]) - E0) / E0
    # measured 1.4e-5 at both steps over 300 s (the exchange with the truncated modes, not a
    # drift in h); the held torque gave -1.2e-3 (100 s, 10 ms)
    assert abs(drift) < 1e-4, drift
