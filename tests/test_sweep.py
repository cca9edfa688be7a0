"""sadacs sweep: the Cartesian product of varied keys, validated before any run."""
from __future__ import annotations

import pytest

from sadacs.scenario import ScenarioError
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
