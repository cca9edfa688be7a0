"""Scenario contract: valid files load, every refusal names the file, the key and the reason."""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest

from sadacs.scenario import ScenarioError, apply_override, load_scenario, parse_scenario

LIB = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
HUB_PLATE = LIB / "hub-plate.toml"


def raw():
    return tomllib.loads(HUB_PLATE.read_text())


def refuse(d, *needles):
    with pytest.raises(ScenarioError) as e:
        parse_scenario(d, source="case.toml")
    msg = str(e.value)
    assert msg.startswith("case.toml: "), msg
    for n in needles:
        assert n in msg, msg
    return msg


@pytest.mark.parametrize("path", sorted(LIB.glob("*.toml")), ids=lambda p: p.stem)
def test_library_scenarios_load(path):
    sc = load_scenario(path)
    assert sc.name == path.stem


def test_unknown_key():
    d = raw()
    d["solver"]["cutof_hz"] = 3.0
    refuse(d, "solver.cutof_hz", "unknown key")


def test_wrong_type():
    d = raw()
    d["solver"]["duration"] = "long"
    refuse(d, "solver.duration")


def test_missing_interface_reference():
    d = raw()
    d["hinges"][0]["inboard"] = "hub.portt"
    refuse(d, "hinges.0.inboard", "portt", "no interface")


def test_unknown_body_reference():
    d = raw()
    d["hinges"][0]["outboard"] = "panle.root"
    refuse(d, "hinges.0.outboard", "unknown body", "panle")


def test_negative_mass():
    d = raw()
    d["components"]["bus"]["mass"] = -3.0
    refuse(d, "components.bus.mass", "greater than 0")


def test_inertia_not_positive_definite():
    d = raw()
    d["components"]["bus"]["inertia"] = [[50, 0, 0], [0, -1, 0], [0, 0, 50]]
    refuse(d, "components.bus.inertia", "positive definite")


def test_inertia_triangle_inequality():
    d = raw()
    d["components"]["bus"]["inertia"] = [[1, 0, 0], [0, 1, 0], [0, 0, 5]]
    refuse(d, "components.bus.inertia", "triangle")


def test_two_roots():
    d = raw()
    d["bodies"].append({"name": "stray", "component": "bus"})
    refuse(d, "bodies.2", "two roots", "stray")


def test_cycle():
    d = raw()
    d["components"]["plate"]["interfaces"]["tip"] = {"face": "x+"}
    d["bodies"].append({"name": "panel2", "component": "plate"})
    d["hinges"] = [
        {"name": "a", "inboard": "panel.tip", "outboard": "panel2.root"},
        {"name": "b", "inboard": "panel2.tip", "outboard": "panel.root"},
    ]
    msg = refuse(d)
    assert "cycle" in msg or "two roots" in msg


def test_sensor_outside_bounding_box():
    d = raw()
    d["components"]["plate"]["sensors"]["tip"] = {"point": [2.5, 0.0, 0.0]}
    refuse(d, "components.plate.sensors.tip.point", "outside the component's bounding box")


def test_unknown_material():
    d = raw()
    d["components"]["plate"]["material"] = "steel"
    refuse(d, "components.plate.material", "steel")


def test_bad_sequence():
    d = raw()
    d["hinges"][0]["sequence"] = "112"
    refuse(d, "hinges.0.sequence", "112")


def test_gimbal_lock_is_refused_with_hinge_name():
    d = raw()
    d["hinges"][0]["sequence"] = "313"
    d["hinges"][0]["free"] = [True, True, True]
    msg = refuse(d, "hinges.0.angles", "shoulder", "gimbal lock")
    assert "triad" in msg  # suggests the remedy


def test_load_on_locked_axis():
    d = raw()
    d["loads"][0]["axis"] = 1
    refuse(d, "loads.0.axis", "locked")


def test_bad_channel():
    d = raw()
    d["outputs"]["channels"].append("sensor.panel.nose.rot")
    refuse(d, "outputs.channels", "no sensor 'nose'")


def test_non_unit_quaternion():
    d = raw()
    d["hinges"][0]["p_triad"] = [1.0, 1.0, 0.0, 0.0]
    refuse(d, "hinges.0.p_triad", "unit norm")


def test_overrides_by_name_and_index():
    sc = load_scenario(HUB_PLATE, ["solver.cutoff_hz=10", "hinges.shoulder.free=[true, true, false]",
                                   "loads.0.profile.peak=5", 'hinges.0.sequence="321"'])
    assert sc.solver.cutoff_hz == 10
    assert sc.hinges[0].free == [True, True, False]
    assert sc.loads[0].profile.peak == 5
    assert sc.hinges[0].sequence == "321"


def test_override_errors_name_the_key():
    with pytest.raises(ScenarioError, match="hinges.elbow"):
        load_scenario(HUB_PLATE, ["hinges.elbow.free=[true,false,false]"])
    with pytest.raises(ScenarioError, match="not a TOML value"):
        load_scenario(HUB_PLATE, ["solver.step=abc"])
    with pytest.raises(ScenarioError, match="solver.stepp"):
        load_scenario(HUB_PLATE, ["solver.stepp=0.1"])


def test_scenario_is_immutable():
    sc = load_scenario(HUB_PLATE)
    with pytest.raises(Exception):
        sc.solver.step = 1.0


def test_apply_override_does_not_touch_other_keys():
    d = raw()
    d0 = copy.deepcopy(d)
    apply_override(d, "solver.step=0.02")
    d0["solver"]["step"] = 0.02
    assert d == d0
