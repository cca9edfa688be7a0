"""Stage 2: the merged model (sadacs.merge + sadacs.modes) against Exudyn's linearisation.

The Exudyn scene (``reference.exudyn_model.build_exudyn``) carries Exudyn's own HCB modes of the
same components (stage 1: same subspaces), real joints for the hinges and torsional springs;
``mbs.ComputeODE2Eigenvalues(ignoreAlgebraicEquations=False)`` linearises it at rest by a
null-space projection of the constraints. Being the same model, the first 10 flexible
frequencies must agree with ``system_modes(merge(system, angles, springs=True))`` far better than
the 1e-4 asked for; observed 1e-9..1e-8 (1e-7 with ring bodies, see ``test_ring_mass_effect``).
"""
import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("exudyn")

import exudyn as exu  # noqa: E402

from sadacs.gimbal import SEQUENCES, rot_axis  # noqa: E402
from sadacs.merge import merge  # noqa: E402
from sadacs.modes import system_modes  # noqa: E402
from sadacs.scenario import load_scenario, parse_scenario  # noqa: E402
from sadacs.system import build_system  # noqa: E402

from reference.exudyn_model import build_exudyn, linearized_frequencies  # noqa: E402

HUB_PLATE = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "hub-plate.toml"
RTOL = 1e-4
N_COMPARE = 10


def _unit(q):
    q = np.asarray(q, float)
    return (q / np.linalg.norm(q)).tolist()


def compare(system, n=N_COMPARE, **kw):
    """(exudyn LinearizedModes, sadacs SystemModes, max relative difference of the first n)."""
    sm = system_modes(merge(system, None, springs=True), system)
    lm = linearized_frequencies(system, **kw)
    assert len(sm.hz) >= n and len(lm.flexible_hz) >= n
    rel = np.abs(lm.flexible_hz[:n] / sm.hz[:n] - 1.0)
    # the skipped modes are rigid in Exudyn too (tiny: numerical noise of its eigensolution)
    assert np.all(np.abs(lm.rigid_hz) < 1e-2), lm.rigid_hz
    assert lm.flexible_hz[0] > 100 * np.abs(lm.rigid_hz).max()
    return lm, sm, rel.max()


# ---------------------------------------------------------------------------------------------
# hub-plate: rigid hub, one plate, one free axis
# ---------------------------------------------------------------------------------------------

HUB_PLATE_CONFIGS = {
    "nominal": [],
    "off1": ["hinges.shoulder.angles=[0.3,0.2,-0.4]"],
    "off2": ["hinges.shoulder.angles=[-0.8,1.1,0.6]",
             f"hinges.shoulder.p_triad={_unit([0.9, 0.1, 0.3, 0.2])}",
             f"hinges.shoulder.q_triad={_unit([0.8, -0.3, 0.3, 0.1])}"],
}


@pytest.mark.parametrize("config", list(HUB_PLATE_CONFIGS))
def test_hub_plate(config):
    # 16 fixed-interface modes so that there are more than 10 flexible system modes
    sc = load_scenario(HUB_PLATE, ["components.plate.fixed_interface_modes=16"] + HUB_PLATE_CONFIGS[config])
    system = build_system(sc, cache_dir=False)
    lm, sm, err = compare(system)
    assert lm.n_rigid == 7
    assert err < RTOL, (config, err)
    assert err < 1e-6          # same model: much better than asked


# ---------------------------------------------------------------------------------------------
# a chain: rigid hub -> arm (two interfaces) -> panel
# ---------------------------------------------------------------------------------------------

def chain_scenario(shoulder_angles, elbow_angles, stiffness=0.0):
    al = {"E": 70e9, "nu": 0.33, "rho": 2700.0}
    return {
        "name": "chain3",
        "materials": {"aluminium": al},
        "components": {
            "bus": {"shape": "rigid", "mass": 300.0, "com": [0.05, 0.0, 0.0],
                    "inertia": [[50.0, 0.0, 0.0], [0.0, 55.0, 1.0], [0.0, 1.0, 60.0]],
                    "interfaces": {"port": {"point": [0.5, 0.1, 0.0]}},
                    "sensors": {"center": {"point": [0.0, 0.0, 0.0]}}},
            "arm": {"shape": "box", "size": [1.0, 0.1, 0.04], "corner": [0.0, -0.05, -0.02],
                    "divisions": [10, 1, 1], "element": "hex27", "material": "aluminium",
                    "fixed_interface_modes": 8,
                    "interfaces": {"root": {"face": "x-"}, "tip": {"face": "x+"}}},
            "plate": {"shape": "box", "size": [1.5, 0.2, 0.02], "corner": [0.0, -0.1, -0.01],
                      "divisions": [15, 1, 1], "element": "hex27", "material": "aluminium",
                      "fixed_interface_modes": 8, "interfaces": {"root": {"face": "x-"}},
                      "sensors": {"tip": {"point": [1.5, 0.0, 0.0]}}},
        },
        "bodies": [{"name": "hub", "component": "bus", "position": [1.0, -2.0, 0.5],
                    "orientation": _unit([0.9, 0.2, -0.1, 0.3])},
                   {"name": "arm", "component": "arm"}, {"name": "panel", "component": "plate"}],
        "hinges": [
            {"name": "shoulder", "inboard": "hub.port", "outboard": "arm.root", "sequence": "321",
             "free": [False, True, False], "angles": list(shoulder_angles),
             "stiffness": [0.0, stiffness, 0.0],
             "p_triad": _unit([0.95, 0.0, 0.2, 0.1]), "q_triad": [1.0, 0.0, 0.0, 0.0]},
            {"name": "elbow", "inboard": "arm.tip", "outboard": "panel.root", "sequence": "313",
             "free": [False, False, False], "angles": list(elbow_angles),
             "p_triad": [1.0, 0.0, 0.0, 0.0], "q_triad": _unit([0.9, -0.2, 0.1, 0.0])},
        ],
    }


CHAIN_CONFIGS = {
    "nominal": ([0.0, 0.0, 0.0], [0.0, 0.5, 0.0]),
    "off1": ([0.5, -0.3, 1.0], [1.0, 1.2, 0.7]),
    "off2": ([-0.7, 0.4, -1.2], [-0.5, 2.4, 2.0]),
}


@pytest.fixture(scope="module")
def chain_systems():
    return {k: build_system(parse_scenario(chain_scenario(*v)), cache_dir=False) for k, v in CHAIN_CONFIGS.items()}


@pytest.mark.parametrize("config", list(CHAIN_CONFIGS))
def test_chain(chain_systems, config):
    system = chain_systems[config]
    lm, sm, err = compare(system)
    assert lm.n_rigid == 7
    assert err < RTOL, (config, err)
    assert err < 1e-6


def test_chain_with_spring():
    """A gimbal spring on the free axis: one more flexible mode, the spring torque's sign right
    (no negative eigenvalue)."""
    system = build_system(parse_scenario(chain_scenario(*CHAIN_CONFIGS["off1"], stiffness=500.0)),
                          cache_dir=False)
    lm, sm, err = compare(system)
    assert lm.n_rigid == 6
    assert err < RTOL and err < 1e-6
    signed = linearized_frequencies(system, signed=True)
    assert signed.hz.min() > -1e-2


def test_marker_frames_match_hinge_kinematics(chain_systems):
    """At the initial state the two markers of every joint coincide; a revolute joint's marker
    frames differ by Rz(theta_k) (its angle IS the Euler angle); a locked hinge's are equal.
    Covers MarkerSuperElementRigid (arm tip), MarkerNodeRigid (arm/panel roots), MarkerBodyRigid."""
    system = chain_systems["off1"]
    scene = build_exudyn(system)
    mbs = scene.mbs
    mbs.Assemble()
    init = exu.ConfigurationType.Initial

    def frame(m):
        p = np.asarray(mbs.GetMarkerOutput(m, exu.OutputVariableType.Position, configuration=init))
        R = np.asarray(mbs.GetMarkerOutput(m, exu.OutputVariableType.RotationMatrix, configuration=init)).reshape(3, 3)
        return p, R

    sh = scene.hinges[system.hinge_index("shoulder")]
    (m0, m1), = sh.axis_markers.values()
    (p0, R0), (p1, R1) = frame(m0), frame(m1)
    np.testing.assert_allclose(p0, p1, atol=1e-12)
    np.testing.assert_allclose(R0.T @ R1, rot_axis(2, CHAIN_CONFIGS["off1"][0][1]), atol=1e-12)
    # the locked elbow: check with the bodies' frames instead (a generic joint has no axis markers)
    el = system.hinges[system.hinge_index("elbow")]
    arm, panel = scene.bodies[el.p_body], scene.bodies[el.q_body]
    Rn = lambda bh: np.asarray(mbs.GetNodeOutput(bh.node, exu.OutputVariableType.RotationMatrix,  # noqa: E731
                                                 configuration=init)).reshape(3, 3)
    from sadacs.gimbal import euler_matrix
    np.testing.assert_allclose(Rn(panel), Rn(arm) @ el.p_triad @ euler_matrix(el.axes, el.angles) @ el.q_triad.T,
                               atol=1e-12)


# ---------------------------------------------------------------------------------------------
# 2 and 3 free axes (ring bodies), springs, all 12 sequences
# ---------------------------------------------------------------------------------------------

MULTI = {
    "313-all-free-springs": ("313", [True, True, True], [100.0, 200.0, 300.0], [0.3, 1.2, -0.4]),
    "123-outer-free-springs": ("123", [True, False, True], [150.0, 0.0, 250.0], [0.3, 0.2, -0.4]),
    "231-two-free": ("231", [True, True, False], [0.0, 0.0, 0.0], [-0.6, 0.5, 0.9]),
    "212-inner-free-spring": ("212", [False, True, True], [0.0, 0.0, 400.0], [0.7, 0.9, 0.2]),
}


@pytest.mark.parametrize("case", list(MULTI))
def test_hub_plate_multi_axis(case):
    seq, free, k, ang = MULTI[case]
    axis = 1 + free.index(True)
    sc = load_scenario(HUB_PLATE, [
        "components.plate.fixed_interface_modes=16", f'hinges.shoulder.sequence="{seq}"',
        f"hinges.shoulder.free={str(free).lower()}", f"hinges.shoulder.stiffness={k}",
        f"hinges.shoulder.angles={ang}", f"loads.drive.axis={axis}",
        f"hinges.shoulder.p_triad={_unit([0.9, 0.1, 0.3, 0.2])}",
        f"hinges.shoulder.q_triad={_unit([0.8, -0.3, 0.3, 0.1])}"])
    system = build_system(sc, cache_dir=False)
    lm, sm, err = compare(system)
    assert lm.n_rigid == 6 + sum(f and kk == 0 for f, kk in zip(free, k))
    assert err < RTOL, (case, err)
    assert err < 1e-5


def _rigid_pair(seq, free, angles, rng):
    q = lambda: _unit(rng.normal(size=4))  # noqa: E731
    return {
        "name": "rigid-pair",
        "components": {
            "bus": {"shape": "rigid", "mass": 300.0, "com": [0.1, 0.0, 0.0],
                    "inertia": [[50.0, 1.0, 0.0], [1.0, 60.0, 2.0], [0.0, 2.0, 70.0]],
                    "interfaces": {"port": {"point": [0.5, 0.2, 0.0]}}},
            "arm": {"shape": "rigid", "mass": 20.0, "com": [0.8, 0.1, 0.0],
                    "inertia": [[1.0, 0.0, 0.0], [0.0, 8.0, 0.1], [0.0, 0.1, 8.5]],
                    "interfaces": {"root": {"point": [0.0, 0.0, 0.05]}}}},
        "bodies": [{"name": "hub", "component": "bus"}, {"name": "link", "component": "arm"}],
        "hinges": [{"name": "h", "inboard": "hub.port", "outboard": "link.root", "sequence": seq,
                    "free": list(free), "angles": list(angles),
                    "stiffness": [100.0 * (k + 1) if free[k] else 0.0 for k in range(3)],
                    "p_triad": q(), "q_triad": q()}]}


def test_all_sequences_and_free_patterns_rigid_pair():
    """Two rigid bodies, a spring on every free axis: the spring frequencies depend on the gimbal
    axes (non-orthogonal Pi, anisotropic inertia, random triads), the signed eigenvalues on the
    spring's sign. 12 sequences x 7 free patterns."""
    rng = np.random.default_rng(7)
    worst = 0.0
    for seq in SEQUENCES:
        for free in itertools.product([False, True], repeat=3):
            if not any(free):
                continue
            system = build_system(parse_scenario(_rigid_pair(seq, free, [0.4, 0.7, -0.5], rng)), cache_dir=False)
            sm = system_modes(merge(system, None, springs=True), system)
            lm = linearized_frequencies(system, signed=True)
            n = len(sm.hz)
            assert n == sum(free)
            assert lm.n_rigid == 6
            assert np.all(lm.flexible_hz > 0), (seq, free, lm.hz)
            err = np.abs(lm.flexible_hz[:n] / sm.hz - 1).max()
            assert err < 1e-5, (seq, free, lm.flexible_hz[:n], sm.hz)
            worst = max(worst, err)
    assert worst < 1e-5


def test_ring_mass_effect():
    """The ring bodies of a 3-free-axis hinge (default 1e-4 kg, 1e-8 kg m^2) against 1e4 times
    lighter ones: the change of the first 10 frequencies stays below 1e-5 relative even near the
    313 singularity (middle angle 0.2 rad amplifies ring rotations by 1/sin 0.2)."""
    sc = load_scenario(HUB_PLATE, [
        "components.plate.fixed_interface_modes=16", 'hinges.shoulder.sequence="313"',
        "hinges.shoulder.free=[true,true,true]", "hinges.shoulder.stiffness=[100,200,300]",
        "hinges.shoulder.angles=[0.3,0.2,-0.4]"])
    system = build_system(sc, cache_dir=False)
    heavy = linearized_frequencies(system)
    light = linearized_frequencies(system, ring_mass=1e-8, ring_inertia=1e-12)
    d = np.abs(heavy.flexible_hz[:10] / light.flexible_hz[:10] - 1).max()
    assert d < 1e-5
    assert np.all(heavy.flexible_hz[:10] <= light.flexible_hz[:10] * (1 + 1e-9))   # added inertia lowers


# ---------------------------------------------------------------------------------------------
# a weak gimbal spring exposes a spurious stiffness in sadacs' K_CC (see the report)
# ---------------------------------------------------------------------------------------------

def _weak_spring_system(k=2.0):
    sc = load_scenario(HUB_PLATE, ["components.plate.fixed_interface_modes=16",
                                   f"hinges.shoulder.stiffness=[0,{k},0]"])
    return build_system(sc, cache_dir=False)


def test_weak_spring_agrees_when_rigid_stiffness_is_exact():
    """With the one-interface plate's K_CC set to its exact value (0: its constraint modes are the
    rigid motions), Exudyn and the merged model agree to 1e-7 even for a 2 N m/rad spring
    (0.06 Hz gimbal mode)."""
    system = _weak_spring_system()
    b = system.body_index("panel")
    rc = system.comps[b]
    K = rc.K.copy()
    K[rc.n_fixed:, rc.n_fixed:] = 0.0
    comps = list(system.comps)
    comps[b] = dataclasses.replace(rc, K=K)
    exact = dataclasses.replace(system, comps=tuple(comps))
    sm = system_modes(merge(exact, None, springs=True), exact)
    lm = linearized_frequencies(system)
    assert np.abs(lm.flexible_hz[:10] / sm.hz[:10] - 1).max() < 1e-7


def test_weak_spring_against_merge():
    """A weak gimbal spring (2 N m/rad) is sensitive to any spurious constraint-mode stiffness:
    sadacs.craig_bampton projects the rigid motions out of K_CC (before: 2.5e-5 off)."""
    system = _weak_spring_system()
    sm = system_modes(merge(system, None, springs=True), system)
    lm = linearized_frequencies(system)
    assert np.abs(lm.flexible_hz[:10] / sm.hz[:10] - 1).max() < 1e-6


def test_the_rings_point_masses_are_taken_off_their_rigid_parent():
    """A ring body's centre is the hinge point, fixed in the parent: the parent's mass properties
    without the rings' point masses, plus those point masses, are the parent's given ones (mass,
    centre of mass and inertia about the origin), so the rings add only their own rotational
    inertia (they had moved a three-axis rigid tree's hinge angles by 4e-5 rad)."""
    from reference.exudyn_model import _without_point_masses
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    I_c, com, m = A @ A.T + 2 * np.eye(3), rng.normal(size=3), 5.0
    pts = [(1e-4, rng.normal(size=3)), (2e-4, rng.normal(size=3))]
    m2, c2, I2 = _without_point_masses(m, com, I_c, pts)
    E = np.eye(3)

    def about_origin(mass, c, I):
        return I + mass * (c @ c * E - np.outer(c, c))
    total_m = m2 + sum(p for p, _ in pts)
    total_first = m2 * c2 + sum(p * x for p, x in pts)
    total_I = about_origin(m2, c2, I2) + sum(p * (x @ x * E - np.outer(x, x)) for p, x in pts)
    assert total_m == pytest.approx(m, rel=1e-15)
    np.testing.assert_allclose(total_first, m * com, rtol=0, atol=1e-14)
    np.testing.assert_allclose(total_I, about_origin(m, com, I_c), rtol=0, atol=1e-13)
    # a body the point masses would leave without mass is left as it is
    assert _without_point_masses(1e-5, com, I_c, pts)[0] == 1e-5
