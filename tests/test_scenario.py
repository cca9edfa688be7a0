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


# -------------------------------------------------------------------------------------------
# "Bad input refused before work": strict types, finite numbers, time grid, sizes, mode counts,
# angles in degrees, file-level problems. Each refusal names the file, the key path and the reason.
# -------------------------------------------------------------------------------------------

def refuse_set(overrides, *needles, path=HUB_PLATE, variant=None):
    with pytest.raises(ScenarioError) as e:
        load_scenario(path, list(overrides), variant)
    msg = str(e.value)
    assert msg.startswith(f"{path}: "), msg
    for n in needles:
        assert n in msg, msg
    return msg


def _variants():
    for p in sorted(LIB.glob("*.toml")):
        for v in tomllib.loads(p.read_text()).get("variants", {}):
            yield pytest.param(p, v, id=f"{p.stem}-{v}")


@pytest.mark.parametrize("path, variant", list(_variants()))
def test_library_variants_load(path, variant):
    assert load_scenario(path, [], variant).name == path.stem


@pytest.mark.parametrize("override, key, got", [
    ("solver.step=true", "solver.step", "the boolean true"),
    ('solver.step="3"', "solver.step", 'the string "3"'),
    ('components.bus.mass="300"', "components.bus.mass", 'the string "300"'),
    ("materials.aluminium.E=false", "materials.aluminium.E", "the boolean false"),
    ("hinges.shoulder.angles=[0, true, 0]", "hinges.0.angles.1", "the boolean true"),
    ("loads.0.profile.peak=true", "loads.0.profile.peak", "the boolean true"),
])
def test_booleans_and_strings_are_not_numbers(override, key, got):
    refuse_set([override], f"{key}: expected a number", got)


@pytest.mark.parametrize("override, key, expected, got", [
    ("solver.residual=1", "solver.residual", "expected true or false", "the integer 1"),
    ('solver.mode_updates="yes"', "solver.mode_updates", "expected true or false", 'the string "yes"'),
    ("hinges.0.free=[0, 1, 0]", "hinges.0.free.1", "expected true or false", "the integer 1"),
    ("components.plate.divisions=[10.0, 1, 1]", "components.plate.divisions.0", "expected an integer",
     "the number 10.0"),
    ("components.plate.fixed_interface_modes=true", "components.plate.fixed_interface_modes",
     "expected an integer", "the boolean true"),
    ("loads.0.axis=2.0", "loads.0.axis", "expected an integer", "the number 2.0"),
    ("name=3", "name", "expected a string", "the integer 3"),
    ("outputs.channels=[1]", "outputs.channels.0", "expected a string", "the integer 1"),
])
def test_no_coercion_of_booleans_integers_strings(override, key, expected, got):
    refuse_set([override], f"{key}: {expected}", got)


def test_integers_are_numbers():
    sc = load_scenario(HUB_PLATE, ["components.bus.mass=300", "solver.duration=3", "loads.0.profile.peak=20",
                                   "components.bus.inertia=[[50, 0, 0], [0, 50, 0], [0, 0, 50]]"])
    assert sc.components["bus"].mass == 300.0 and isinstance(sc.components["bus"].mass, float)
    assert sc.solver.duration == 3.0 and sc.loads[0].profile.peak == 20.0


GIMBAL_PD = ('controllers=[{kind="gimbal_pd", hinge="shoulder", axis=2, kp=%s, kd=1.0, '
             'command={kind="slew", angle=%s, start=0.0, duration=1.0}}]')


@pytest.mark.parametrize("overrides, key", [
    (["hinges.shoulder.damping=[nan, 0, 0]"], "hinges.0.damping.0"),
    (["hinges.shoulder.stiffness=[0, inf, 0]"], "hinges.0.stiffness.1"),
    (["hinges.shoulder.rates=[0, inf, 0]"], "hinges.0.rates.1"),
    (["hinges.shoulder.angles=[0, nan, 0]"], "hinges.0.angles.1"),
    (["bodies.hub.angular_velocity=[nan, 0, 0]"], "bodies.0.angular_velocity.0"),
    (["bodies.hub.velocity=[0, 0, -inf]"], "bodies.0.velocity.2"),
    (["bodies.hub.position=[inf, 0, 0]"], "bodies.0.position.0"),
    (["loads.0.profile.peak=nan"], "loads.0.profile.peak"),
    (["loads.0.profile.start=-inf"], "loads.0.profile.start"),
    (["loads.0.profile.duration=inf"], "loads.0.profile.duration"),
    (['loads.0.profile={kind="table", times=[0, 1], values=[0, inf]}'], "loads.0.profile.values.1"),
    (['loads.0.profile={kind="table", times=[0, nan], values=[0, 1]}'], "loads.0.profile.times.1"),
    (["loads=[]", GIMBAL_PD % ("nan", "0.5")], "controllers.0.kp"),
    (["loads=[]", GIMBAL_PD % ("1.0", "inf")], "controllers.0.command.angle"),
    (["materials.aluminium.E=inf"], "materials.aluminium.E"),
    (["materials.aluminium.nu=nan"], "materials.aluminium.nu"),
    (["materials.aluminium.rho=inf"], "materials.aluminium.rho"),
    (["components.bus.mass=inf"], "components.bus.mass"),
    (["components.bus.com=[0, nan, 0]"], "components.bus.com.1"),
    (["components.plate.size=[inf, 0.2, 0.02]"], "components.plate.size.0"),
    (["components.plate.sensors.tip.point=[nan, 0, 0]"], "components.plate.sensors.tip.point.0"),
    (["solver.duration=inf"], "solver.duration"),
    (["solver.cutoff_hz=nan"], "solver.cutoff_hz"),
    (["reference.tolerance=inf"], "reference.tolerance"),
])
def test_non_finite_numbers_are_refused(overrides, key):
    refuse_set(overrides, f"{key}: expected a finite number")


def test_non_finite_reference_step_is_refused():
    refuse_set(["reference.step=nan"], "reference.step", "positive finite number")
    refuse_set(["reference.step=inf"], "reference.step", "positive finite number")
    refuse_set(['reference.step="fast"'], "reference.step", '"auto"', 'the string "fast"')


def test_step_longer_than_duration():
    refuse_set(["solver.step=10"], "solver.step: 10 s is longer than solver.duration = 5 s")
    sc = load_scenario(HUB_PLATE, ["solver.step=5", "solver.duration=5"])     # one step: fine
    assert sc.solver.step == sc.solver.duration


def test_duration_not_a_whole_number_of_steps():
    refuse_set(["solver.step=2", "solver.duration=3"], "solver.duration", "not a whole number", "t = 4 s")
    # 3333.3 steps: the samples would end 1e-3 s early, a third of a step (it was accepted while
    # the tolerance was 1e-3 of the duration: a 10 000-step run could end 10 steps off, silently)
    refuse_set(["solver.step=0.003", "solver.duration=10", "reference.step=1e-3"], "solver.duration",
               "not a whole number", "3333 steps", "t = 9.999 s")
    refuse_set(["solver.duration=2.0015"], "solver.duration", "not a whole number")
    # a decimal duration that is a multiple up to rounding is one: 0.1 / 0.001 = 100.00000000000001
    sc = load_scenario(HUB_PLATE, ["solver.step=0.001", "solver.duration=0.1", "reference.step=1e-4"])
    assert round(sc.solver.duration / sc.solver.step) == 100


def test_an_element_of_an_array_is_set_where_the_file_has_the_array():
    sc = load_scenario(HUB_PLATE, ["hinges.shoulder.angles.1=0.5"])      # the file gives angles
    assert sc.hinges[0].angles[1] == 0.5
    # the root's position is left at its default: no array to index; the message says what to do
    refuse_set(["bodies.0.position.2=1.0"], "bodies.0.position is not given in the file",
               "--set bodies.0.position=[...]")


def test_auto_reference_needs_room_to_refine():
    # "auto" starts at solver.step / 4 and halves: a min_step above its first halving left one run
    # and a raw warning ("last change None")
    refuse_set(['reference.step="auto"', "reference.min_step=0.01"], "reference.min_step", '"auto"',
               "<= 0.000625 s")
    load_scenario(HUB_PLATE, ['reference.step="auto"'], "ci")


def test_reference_step_longer_than_solver_step():
    refuse_set(["reference.step=0.01"], "reference.step: 0.01 s is longer than solver.step = 0.005 s")
    load_scenario(HUB_PLATE, ["reference.step=0.005"])
    # "auto" starts at solver.step / 4: a min_step above reference.step's default is fine there
    load_scenario(HUB_PLATE, ['reference.step="auto"', "reference.min_step=5e-4"])


def test_min_step_above_reference_step():
    refuse_set(["reference.min_step=0.002"], "reference.min_step: 0.002 s is larger than reference.step = 0.001 s")


@pytest.mark.parametrize("element, divisions, nodes", [
    ("hex27", [1000, 1000, 1000], "8,012,006,001 nodes"),
    ("hex27", [100, 20, 2], "201 x 41 x 5"),
    ("hex8", [100, 100, 100], "1,030,301 nodes"),
    ("hex8i", [58, 58, 58], "205,379 nodes"),
])
def test_mesh_too_large_is_refused_before_meshing(element, divisions, nodes, monkeypatch):
    import sadacs.fe
    monkeypatch.setattr(sadacs.fe, "box_mesh", None)           # validation must not mesh
    if "x" in nodes:      # 201 x 41 x 5 = 41,205 nodes: fits
        load_scenario(HUB_PLATE, [f"components.plate.divisions={divisions}", f'components.plate.element="{element}"'])
        return
    refuse_set([f"components.plate.divisions={divisions}", f'components.plate.element="{element}"'],
               "components.plate.divisions", nodes, "above the limit of 200,000 nodes", "GiB")


def test_mesh_at_the_node_limit_is_accepted():
    sc = load_scenario(HUB_PLATE, ["components.plate.divisions=[57, 57, 57]", 'components.plate.element="hex8"'])
    assert sc.components["plate"].n_nodes == 58 ** 3 <= 200_000


def test_too_many_output_samples():
    refuse_set(["solver.step=1e-12"], "solver.step", "5e+12 output samples", "above the limit of 2e+07", "TiB")
    refuse_set(["solver.duration=200000", "solver.step=0.01", "reference.step=0.01"], "solver.step",
               "2e+07 output samples")
    load_scenario(HUB_PLATE, ["solver.duration=100000", "solver.step=0.01"])


def test_more_fixed_interface_modes_than_interior_dofs():
    # hub-plate's plate: 41 x 3 x 3 = 369 nodes, 9 on the root face: 360 interior nodes, 1080 dof
    msg = refuse_set(["components.plate.fixed_interface_modes=1081"], "components.plate.fixed_interface_modes",
                     "1081 asked", "'plate'", "only 1080 interior degrees of freedom")
    assert "360 of its 369 nodes" in msg
    assert load_scenario(HUB_PLATE, ["components.plate.fixed_interface_modes=1080"])
    # Python callers may still ask for "all" with a large number (the reduction keeps what exists)
    d = raw()
    d["components"]["plate"]["fixed_interface_modes"] = 10_000
    assert parse_scenario(d).components["plate"].fixed_interface_modes == 10_000
    with pytest.raises(ScenarioError, match="only 1080 interior"):
        parse_scenario(d, clip_modes=False)


def test_interface_node_count_matches_the_mesh():
    """The grid count behind the mode check equals the interface node sets of the built mesh
    (faces, points with a radius, a point's nearest node and its elements)."""
    from sadacs.components import box_component
    from sadacs.scenario import BoxComponent, Material, interface_node_count
    al = Material(E=70e9, nu=0.33, rho=2700.0)
    specs = [c for p in sorted(LIB.glob("*.toml")) for c in load_scenario(p).components.values()
             if isinstance(c, BoxComponent)]
    patches = [{"a": {"point": [0.0, 0.0, 0.0]}, "b": {"point": [1.0, 0.1, 0.1], "radius": 0.2}},
               {"c": {"point": [0.5, 0.15, 0.2]}, "d": {"face": "z-"}},
               {"e": {"point": [0.625, 0.0, 0.1]}},          # a tie between two nodes (hex8i)
               {"f": {"face": "y+"}, "g": {"face": "x-"}, "h": {"face": "x+"}}]     # faces sharing edges
    for el in ("hex27", "hex8i"):
        for ifs in patches:
            specs.append(BoxComponent(shape="box", size=[1.0, 0.3, 0.2], corner=[0.0, -0.15, 0.0],
                                      divisions=[4, 2, 1], element=el, material="al", fixed_interface_modes=1,
                                      interfaces=ifs))
    from sadacs import fe
    from sadacs.components import _patch_nodes
    for spec in specs:
        nodes, elements = fe.box_mesh(spec.size, spec.corner, spec.divisions, spec.element)
        on = set()
        for p in spec.interfaces.values():      # the builder's own node sets (overlaps allowed here)
            on |= set(_patch_nodes(nodes, elements, p, "x").tolist())
        assert interface_node_count(spec) == len(on)
    for spec in specs[:8]:                      # and the built component itself
        comp = box_component("x", spec, al)
        assert interface_node_count(spec) == len(set().union(*(set(s.nodes.tolist()) for s in comp.interfaces)))


@pytest.mark.parametrize("override, key, hint", [
    ("hinges.shoulder.angles=[0, 90, 0]", "hinges.0.angles", "did you mean 1.5708?"),
    ("hinges.shoulder.angles=[-180, 0, 0]", "hinges.0.angles", "did you mean -3.1416?"),
    (GIMBAL_PD % ("1.0", "90"), "controllers.0.command.angle", "did you mean 1.5708?"),
])
def test_angles_in_degrees_are_refused_with_a_hint(override, key, hint):
    refuse_set(["loads=[]", override], f"{key}: ", "radians", hint)


def test_angles_up_to_two_pi_are_accepted():
    sc = load_scenario(HUB_PLATE, ["loads=[]", GIMBAL_PD % ("1.0", "6.283185307179586"),
                                   "hinges.shoulder.angles=[-6.2, 0.5, 6.28]"])
    assert sc.controllers[0].command.angle == pytest.approx(2 * 3.141592653589793)


# -- file-level problems: a clean ScenarioError (and exit code 2), never a traceback ----------

def _file(tmp_path, content: bytes, name="case.toml"):
    p = tmp_path / name
    p.write_bytes(content)
    return p


@pytest.mark.parametrize("content, reason", [
    (b"", "the file is empty"),
    (b"   \n# only a comment\n", "the file is empty"),
    (b"\x00\x01\x02binary\xff", "a binary file"),
    ('name = "caf\u00e9"\n'.encode("latin-1"), "not UTF-8 text (invalid byte 0xe9"),
    (b"a = " + b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
    (b"name = \n", "not valid TOML"),
], ids=["empty", "comment-only", "binary", "latin-1", "deep-nesting", "bad-toml"])
def test_bad_files(tmp_path, content, reason):
    p = _file(tmp_path, content)
    refuse_set([], reason, path=p)


def test_directory_and_missing_file(tmp_path):
    refuse_set([], "is a directory", path=tmp_path)
    refuse_set([], "no such scenario file", path=tmp_path / "nope.toml")


def test_utf8_bom_is_accepted(tmp_path):
    p = _file(tmp_path, b"\xef\xbb\xbf" + HUB_PLATE.read_bytes())
    assert load_scenario(p).name == "hub-plate"


@pytest.mark.parametrize("variants, variant, needles", [
    ("variants = 3", "ci", ["variants: expected a table of named variants", "the integer 3"]),
    ("variants.ci = 3", "ci", ["variants.ci: expected a table", "the integer 3"]),
    ('variants.ci.overrides = "solver.step=0.01"', "ci", ["variants.ci.overrides: expected an array of strings"]),
    ("variants.ci.overrides = [1]", "ci", ["variants.ci.overrides.0: expected a string", "the integer 1"]),
    ('variants.ci.overrides = ["solver.step"]', "ci", ["variants.ci.overrides.0", "expected KEY=VALUE"]),
    ('variants.ci.overrides = ["solver.stepp=1"]', "ci", ["solver.stepp: unknown key"]),
    ('variants.ci.overrides = ["solver.step=1"]', "fast", ["variants.fast: no such variant", "['ci']"]),
    # not selected: still checked by the schema
    ("variants.ci.overrides = [1]", None, ["variants.ci.overrides.0: expected a string"]),
    ('variants.ci.overrides = ["solver.step"]', None, ["variants.ci.overrides", "expected KEY=VALUE"]),
    ("variants = 3", None, ["variants: expected a table"]),
])
def test_malformed_variants(tmp_path, variants, variant, needles):
    text = variants + "\n" + HUB_PLATE.read_text().split("[variants.ci]")[0]     # top-level keys first
    refuse_set([], *needles, path=_file(tmp_path, text.encode()), variant=variant)


@pytest.mark.parametrize("override, needles", [
    ("solver.duration.x=1", ["--set solver.duration.x", "solver.duration is the number 5.0, not a table"]),
    ("hinges.0.name.x=1", ["--set hinges.0.name.x", "hinges.0.name is the string"]),
    ("solver.step", ["--set 'solver.step'", "expected KEY=VALUE"]),
    ("solver.step=", ["--set solver.step", "no value after '='"]),
    ("=3", ["empty key"]),
    ("solver..step=3", ["empty key"]),
    ("solver.step=abc", ["--set solver.step", "not a TOML value", 'strings need quotes'], ),
    ("solver.step=1\nw = 2", ["--set solver.step", "more than one TOML value"]),
    ("solver.step=" + "[" * 100_000, ["--set solver.step", "nested too deeply"]),
    ("hinges.elbow.free=[true,false,false]", ["--set hinges.elbow.free", "no entry named 'elbow'"]),
    ("loads.3.peak=1", ["--set loads.3.peak", "index 3 out of range"]),
], ids=lambda v: v[:40] if isinstance(v, str) else None)
def test_bad_overrides(override, needles):
    refuse_set([override], *needles)


def test_many_problems_are_capped():
    d = raw()
    d["outputs"]["channels"] = list(range(100))
    msg = refuse(d, "outputs.channels.0: expected a string", "... and 80 more problems")
    assert msg.count("\n") == 20


@pytest.mark.parametrize("case", ["empty", "dir", "binary", "deep", "set-through-scalar", "bad-variant"])
def test_cli_exit_code_2_without_traceback(tmp_path, capsys, case):
    from sadacs.cli import main
    files = {"empty": b"", "binary": b"\x00\x01", "deep": b"a = " + b"[" * 100_000,
             "bad-variant": b"variants.ci = 3\n" + HUB_PLATE.read_text().split("[variants.ci]")[0].encode()}
    path = tmp_path if case == "dir" else HUB_PLATE if case == "set-through-scalar" else _file(tmp_path, files[case])
    argv = ["modes", str(path)]
    if case == "set-through-scalar":
        argv += ["--set", "solver.duration.x=1"]
    if case == "bad-variant":
        argv += ["--variant", "ci"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: ") and "Traceback" not in err


@pytest.mark.parametrize("angles, needle", [
    ("nohinge=0,0,0.1", "unknown hinge 'nohinge' (hinges: ['shoulder'])"),
    ("shoulder=0,0", "give three angles a1,a2,a3 (rad), got 2"),
    ("shoulder=a,b,c", "angles must be numbers (rad)"),
    ("shoulder=0,nan,0", "angles must be finite numbers"),
    # the check of the file's own angles (hinges.N.angles = [0, 0, 90] is refused so)
    ("shoulder=0,0,90", "angle 3 = 90 is beyond 2 pi in magnitude: angles are in radians; did you mean 1.5708?"),
], ids=["unknown-hinge", "two-angles", "not-numbers", "nan", "degrees"])
def test_cli_modes_refuses_bad_angles_with_the_file_and_the_option(capsys, angles, needle):
    """``modes --angles`` refusals exit 2 naming the file and the option, before the system is
    built (they exited 1 without the file, and 90 was taken as 90 rad)."""
    from sadacs.cli import main
    assert main(["modes", str(HUB_PLATE), "--variant", "ci", "--angles", angles]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {HUB_PLATE}: --angles '{angles}': ") and needle in err, err
    assert "Traceback" not in err


SPIN_UP = LIB / "spin-up-beam.toml"


def test_linearize_says_it_is_the_open_loop_plant(capsys):
    """A scene with controllers gets a note that linearize leaves them open (closed-loop-slew's
    PD read as the open-loop plant's poles without a word); a scene without gets none."""
    import json
    from sadacs.cli import main
    for path, noted in ((LIB / "closed-loop-slew.toml", True), (HUB_PLATE, False)):
        assert main(["linearize", str(path), "--variant", "ci", "--json"]) == 0
        notes = json.loads(capsys.readouterr().out)["notes"]
        assert any("open-loop plant" in n and "gimbal_pd" in n for n in notes) == noted, notes


@pytest.mark.parametrize("command", ["modes", "linearize"])
def test_modes_and_linearize_say_they_leave_a_spin_out(capsys, command):
    """``modes`` and ``linearize`` are about rest: a scene that starts spinning (or is spun up)
    gets a note saying the spin's effect on the stiffness is not in them (the rotating
    cantilever's lambda_1 at gamma = 6 is 7.36 with stiffening, 3.516 from them, without a
    word), in the text and in ``--json``'s ``notes``; a scene at rest gets none."""
    import json
    from sadacs.cli import main
    spun = ["--set", "bodies.hub.angular_velocity=[0.0, 0.0, 0.5]"]
    by_hinge = ["--set", "hinges.0.rates=[0.0, 5.0, 0.0]"]        # an appendage spun by its hinge
    for extra, noted in (([], None), (spun, 0.5), (by_hinge, 5)):
        assert main([command, str(HUB_PLATE), "--variant", "ci", "--json"] + extra) == 0
        out = capsys.readouterr()
        notes = json.loads(out.out)["notes"]
        assert bool(notes) == (noted is not None)
        if noted is not None:
            assert f"note: hub-plate: the scene spins (up to {noted:g} rad/s)" in out.err
        else:
            assert "note:" not in out.err
        assert all("geometric stiffening" in n for n in notes)


@pytest.mark.parametrize("command", ["modes", "simulate", "linearize", "sweep", "reference", "compare", "bench"])
def test_cli_refuses_a_repeated_variant(tmp_path, capsys, command):
    """``--variant ci --variant w4`` is refused (exit 2) by every command that takes it: the last
    one was silently kept. It is refused before the file is read: the unknown key set behind it
    is never reached."""
    from comparisons.cli import main
    extra = {"simulate": ["-q", "-o", str(tmp_path / "v.csv")], "reference": ["-q", "-o", str(tmp_path / "r.csv")],
             "sweep": ["-q", "--vary", "solver.cutoff_hz=[10.0]", "-o", str(tmp_path / "s.csv")],
             "compare": ["-q", "--out", str(tmp_path / "cmp")], "bench": ["-q", "--out", str(tmp_path / "bench"), "--quick"]}
    argv = [command, str(SPIN_UP), "--variant", "ci", "--variant", "w4", "--set", "solver.stepp=1"]
    assert main(argv + extra.get(command, [])) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {SPIN_UP}: --variant given 2 times ('ci', 'w4'): give one"), err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("command, option, value", [
    ("compare", "--repeats", "0"), ("compare", "--repeats", "-2"),
    ("bench", "--repeats", "0"), ("bench", "--ref-repeats", "-1"),
    ("sweep", "--workers", "0"), ("sweep", "--workers", "-3"),
])
def test_cli_refuses_counts_below_one(tmp_path, capsys, command, option, value):
    """Every count option (repeats, workers) is refused below 1 (exit 2), before the file is
    read: 0 and -2 repeats were taken as 1, 0 workers as a sequential sweep."""
    from comparisons.cli import main
    extra = {"sweep": ["--vary", "solver.cutoff_hz=[10.0]", "-o", str(tmp_path / "s.csv")],
             "compare": ["--out", str(tmp_path / "cmp")], "bench": ["--out", str(tmp_path / "bench"), "--quick"]}
    argv = [command, str(HUB_PLATE), "--variant", "ci", "--set", "solver.stepp=1", "-q", f"{option}={value}"]
    assert main(argv + extra[command]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {HUB_PLATE}: {option} {value}: must be a positive integer"), err
    assert not any(tmp_path.iterdir())


LONE_RIGID = """
name = "lone-rigid"
[components.bus]
shape = "rigid"
mass = 2.0
inertia = [[2.0, 0, 0], [0, 3.0, 0], [0, 0, 4.0]]
sensors.c = { point = [0.0, 0.0, 0.0] }
[[bodies]]
name = "hub"
component = "bus"
angular_velocity = [0.0, 0.0, 0.1]
[[loads]]
name = "tq"
kind = "body_torque"
body = "hub"
sensor = "c"
vector = [0.0, 0.0, 0.5]
profile = { kind = "step", PEAK start = 0.0 }
[outputs]
channels = ["body.hub.rate"]
[solver]
duration = 1.0
step = 0.01
"""


def test_a_lone_rigid_body_needs_no_interface_and_a_null_load_is_said(tmp_path, capsys):
    """A rigid component joined to nothing needs no interface (SCENARIOS.md asks none; it was
    refused: "components.bus.interfaces: missing"): a free body under a body torque spins up as
    w = w0 + T t / J; ``modes`` works on it. A load that applies nothing (a step without
    ``peak``, whose default is 0) is said, not run silently as a body at rest."""
    import numpy as np
    import pandas as pd

    from sadacs.cli import main
    f = tmp_path / "lone.toml"
    f.write_text(LONE_RIGID.replace("PEAK", "peak = 1.0,"))
    out = tmp_path / "r.csv"
    assert main(["simulate", str(f), "-q", "-o", str(out)]) == 0
    df = pd.read_csv(out)
    np.testing.assert_allclose(df["body.hub.rate.z"], 0.1 + 0.5 / 4.0 * df["t"], rtol=0, atol=1e-12)
    assert "applies nothing" not in capsys.readouterr().err
    assert main(["modes", str(f), "--json"]) == 0
    capsys.readouterr()
    f.write_text(LONE_RIGID.replace("PEAK", ""))
    assert main(["simulate", str(f), "-q", "-o", str(tmp_path / "z.csv")]) == 0
    err = capsys.readouterr().err
    assert "load 'tq' applies nothing: its step profile is zero at every time (peak 0, the default)" in err
    assert "no output channels" not in err
    # a file without [outputs] runs, and says that its table is the time alone
    head, _, tail = LONE_RIGID.replace("PEAK", "peak = 1.0,").partition("[outputs]")
    f.write_text(head + "\n".join(tail.splitlines()[2:]))
    assert main(["simulate", str(f), "-q", "-o", str(tmp_path / "t.csv")]) == 0
    assert "no output channels" in capsys.readouterr().err
    assert list(pd.read_csv(tmp_path / "t.csv").columns) == ["t"]
