"""The rigid motion's velocity-product inertial loads on the flexible model
(``solver.inertial_loads``, :mod:`sadacs.inertial`): the component integrals they use, and the
centrifugal stretch of a spinning rod against its closed form."""
import numpy as np
import pytest

from sadacs.components import transport
from sadacs.craig_bampton import rigid_accel_loads
from sadacs.rotations import exp_so3, matrix_to_quat, quat_to_matrix
from sadacs.scenario import load_scenario
from sadacs.simulate import Simulator

ROD = "tests/data/spin_arm_rod.toml"
RHO, E = 2700.0, 7.0e10


def _tip_stretch(overrides, R0):
    """(sadacs' steady tip stretch, the closed form rho W^2 / E (R0 L^2 / 2 + L^3 / 3)) of the
    rod (L = 1 m, root at radius R0) spinning at the rod's rate W: sigma(r) = rho W^2 (r_tip^2 -
    r^2) / 2 integrated over the rod."""
    sc = load_scenario(ROD, overrides=[f"components.arm.interfaces.tip.point=[{R0}, 0.0, 0.0]", *overrides])
    df = Simulator(sc).run().to_frame()
    W = df["body.rod.rate.z"].to_numpy()
    ux = df["sensor.rod.tip.disp.x"].to_numpy()
    exact = RHO * W ** 2 / E * (R0 / 2 + 1.0 / 3)
    return ux, exact


def _rigid_coordinates(c):
    """(n, 6): the component coordinates of its rigid motions about the origin."""
    R = np.zeros((c.n, 6))
    R[c.n_fixed:] = np.vstack([transport(p) for p in c.interface_points])
    return R


def test_component_integrals_are_the_rigid_bodys_on_its_rigid_motions():
    """accel_loads = T^T M X (X: the twelve fields at the nodes). Its rigid columns are the
    reduced mass matrix on the rigid coordinates (T reproduces a rigid motion exactly), and the
    rigid motions' share of every column, R^T T^T M X = G^T M X, is the rigid body's closed form
    (force E h, moment eps (S E), S = tr(J)/2 I - J from the same mass matrix)."""
    sim = Simulator(load_scenario(ROD, overrides=["solver.inertial_loads=true"]))
    rod = sim.system.comps[sim.system.body_index("rod")]
    R = _rigid_coordinates(rod)
    A = rod.accel_loads
    scale = np.abs(A).max()
    assert np.abs(A[:, :6] - rod.M @ R).max() < 1e-10 * scale
    assert np.abs(R.T @ A - rigid_accel_loads(R.T @ rod.M @ R)).max() < 1e-10 * scale
    # the linear fields load the fixed-interface modes (they are not rigid motions)
    assert np.abs(A[:rod.n_fixed, 6:]).max() > 1e-3 * scale
    # a rigid component: its coordinates are its rigid motions
    arm = sim.system.comps[sim.system.body_index("arm")]
    assert np.allclose(arm.accel_loads[:, :6], arm.M)


def test_a_lumped_masss_spin_moment_is_its_own():
    """A lumped mass with an inertia J rides on its patch's rigid fit, which has no rotation
    under a symmetric linear field: its share of the integrals is the rigid body's about its
    point, the force m E p and the moment eps(S_p E), S_p = tr(J)/2 I - J. Checked through the
    identity above, which holds only with that share (off by 0.013 x J's scale without it)."""
    sim = Simulator(load_scenario(ROD, overrides=[
        "solver.inertial_loads=true",
        "components.rod.masses=[{point = [0.9, 0.0, 0.0], mass = 2.0, "
        "inertia = [[0.02, 0.0, 0.0], [0.0, 0.005, 0.0], [0.0, 0.0, 0.01]]}]"]))
    rod = sim.system.comps[sim.system.body_index("rod")]
    R = _rigid_coordinates(rod)
    A = rod.accel_loads
    assert np.abs(R.T @ A - rigid_accel_loads(R.T @ rod.M @ R)).max() < 1e-10 * np.abs(A).max()


def test_spinning_rod_stretches_as_the_closed_form_at_second_order_in_the_mesh():
    """A rod on a rigid arm spinning at 50 rad/s about the hub: its tip stretch from the
    centrifugal load, with root radius 0 (the linear field w x (w x x) alone) and 2 m (plus the
    body origin's centripetal acceleration), against rho W^2 / E (R0 L^2 / 2 + L^3 / 3). The axial
    modes lie above the cutoff: eq 23 holds the stretch quasi-statically from the first step
    on (the input before t = 0 is zero). Error 3.6 % at 4 hex27 elements, 0.9 % at 8: second
    order."""
    for R0 in (0.0, 2.0):
        errs = []
        for div in (4, 8):
            ux, exact = _tip_stretch([f"components.rod.divisions=[{div}, 1, 1]", "solver.inertial_loads=true"], R0)
            steady = ux[1:]
            assert np.ptp(steady) < 1e-9 * abs(steady.mean())
            errs.append(abs(steady[-1] / exact[-1] - 1.0))
        assert errs[1] < 0.015
        order = np.log2(errs[0] / errs[1])
        assert 1.7 < order < 2.3, (R0, errs)


def test_without_inertial_loads_the_rod_does_not_stretch():
    """The paper's FB: no load, no stretch (and the plant has no field inputs)."""
    sc = load_scenario(ROD)
    assert not sc.solver.inertial_loads
    sim = Simulator(sc)
    assert sim.plant.inputs.inertial == () and len(sim.inl_rows) == 0
    ux = sim.run().to_frame()["sensor.rod.tip.disp.x"].to_numpy()
    assert np.abs(ux).max() == 0.0


@pytest.mark.parametrize("name", ["paper-tree-slew", "hub-plate"])
def test_compiled_loop_equals_python_loop_with_inertial_loads(name):
    """The compiled sample loop computes the fields as the Python loop does (same kernels)."""
    sc = load_scenario(f"comparisons/scenarios/{name}.toml", variant="ci",
                       overrides=["solver.inertial_loads=true", "solver.duration=2.0"])
    sim = Simulator(sc)
    a = sim.run().data
    b = sim.run(loop="python").data
    span = np.ptp(a, axis=0) + 1e-300
    assert np.max(np.abs(a - b) / span) < 1e-10


def test_exudyns_floating_frame_rod_stretches_about_what_sadacs_holds():
    """The fully nonlinear reference has the centrifugal loads by construction. Started
    undeformed at 50 rad/s, its rod vibrates axially (1.3 kHz, undamped) between 0 and twice
    the stretch; the middle of that swing equals sadacs' quasi-static stretch with
    ``inertial_loads`` (measured 0.1 % at root radius 0 and 2 m), which without them is zero."""
    from reference.exudyn_run import run_reference
    for R0 in (0.0, 2.0):
        sc = load_scenario(ROD, overrides=[f"components.arm.interfaces.tip.point=[{R0}, 0.0, 0.0]",
                                           "solver.duration=0.02"])
        x = run_reference(sc, step=2.5e-5, progress=False).result.to_frame()["sensor.rod.tip.disp.x"].to_numpy()
        middle = 0.5 * (x.max() + x.min())
        on = Simulator(sc, inertial_loads=True).run().to_frame()["sensor.rod.tip.disp.x"].to_numpy()
        assert abs(on[-1] / middle - 1.0) < 0.01, (R0, on[-1], middle)


def test_fields_are_the_classical_accelerations_at_zero_generalised_accelerations():
    """The kernel's fields against a second difference of the forward kinematics along the
    motion with zero generalised accelerations (hinge angles linear in time, the root's body
    twist constant): every body's points x = 0, e_1, e_2, e_3 of paper-tree-slew (three
    flexible wings on a flexible bus, gimbal rates and root rates all nonzero) accelerate as
    R_b (a_O + alpha x x + (w w' - |w|^2 I) x)."""
    from sadacs import rigid as rb
    from sadacs.inertial import inertial_inputs
    sc = load_scenario("comparisons/scenarios/paper-tree-slew.toml", variant="ci",
                       overrides=["solver.inertial_loads=true"])
    sim = Simulator(sc)
    rng = np.random.default_rng(3)
    nf = sim.n_free
    q = sim.q0.copy()
    q[3:7] = rng.standard_normal(4)
    q[3:7] /= np.linalg.norm(q[3:7])
    q[7:] = rng.uniform(-1.0, 1.0, nf)
    v = rng.uniform(-0.7, 0.7, 6 + nf)
    rows = sim.inl_rows
    u = np.zeros(sim.n_in)
    c0 = sim.plant.inputs.i_inertial
    inertial_inputs(sim.packed, q, v, rows, u, c0)
    vb, wb = v[:3], v[3:6]

    def pose(t):
        """Body rotations and origins at time t of the zero-acceleration motion."""
        qt = q.copy()
        qt[7:] = q[7:] + t * v[6:]
        # root: R(t) = R exp(t [w]); r(t) = r + int_0^t R(s) v_b ds (Gauss-Legendre, 8 points)
        Rq = quat_to_matrix(q[3:7])
        xs, ws = np.polynomial.legendre.leggauss(8)
        s = 0.5 * t * (xs + 1.0)
        qt[0:3] = q[0:3] + 0.5 * t * sum(wi * (Rq @ exp_so3(si * wb) @ vb) for si, wi in zip(s, ws))
        qt[3:7] = matrix_to_quat(Rq @ exp_so3(t * wb))
        k = rb.forward_kinematics(sim.tree, qt)
        return k.R, k.r

    d = 2e-4
    (Rm, rm), (R_, r_), (Rp, rp) = pose(-d), pose(0.0), pose(d)
    for j, b in enumerate(rows):
        w = u[c0 + 12 * j:c0 + 12 * (j + 1)]
        a0, al, s6 = w[:3], w[3:6], w[6:]
        A = np.array([[s6[0], s6[3], s6[4]], [s6[3], s6[1], s6[5]], [s6[4], s6[5], s6[2]]])
        for x in np.vstack([np.zeros(3), np.eye(3)]):
            P = [Ri[b] @ x + ri[b] for Ri, ri in ((Rm, rm), (R_, r_), (Rp, rp))]
            fd = (P[2] - 2 * P[1] + P[0]) / d ** 2
            field = R_[b] @ (a0 + np.cross(al, x) + A @ x)
            assert np.linalg.norm(fd - field) < 1e-5 * max(1.0, np.linalg.norm(field)), (b, x, fd, field)


def test_the_coverage_says_where_the_component_modes_hold_no_stretch():
    """The spin-up beam keeps 10 fixed-interface modes, all bending and torsion: none carries
    its centrifugal stretch (1.65e-4 m at the tip by hand), which the loads then cannot produce;
    eq 23 does not make up for component modes never kept. The coverage says so for spins about
    y and z; with 20 modes the stretch is kept (an axial mode among them: 98 % of the hand value
    at the end of the ci run, 3.4 rad/s)."""
    from sadacs.inertial import inertial_coverage, spin_field
    sc = load_scenario("comparisons/scenarios/spin-up-beam.toml", variant="ci",
                       overrides=["solver.inertial_loads=true", "solver.duration=4.0"])
    sim = Simulator(sc)
    beam = sim.system.comps[sim.system.body_index("beam")]
    assert inertial_coverage(beam, spin_field([0, 0, 1])) < 0.01
    assert inertial_coverage(beam, spin_field([0, 1, 0])) < 0.01
    res = sim.run()
    assert np.abs(res.to_frame()["sensor.beam.tip.disp.x"]).max() < 1e-12
    sc20 = load_scenario("comparisons/scenarios/spin-up-beam.toml", variant="ci",
                         overrides=["solver.inertial_loads=true", "components.beam.fixed_interface_modes=20"])
    sim20 = Simulator(sc20)
    assert inertial_coverage(sim20.system.comps[sim20.system.body_index("beam")], spin_field([0, 0, 1])) > 0.9
    df = sim20.run().to_frame()
    W = df["hinge.hub.rate3"].to_numpy()[-1]            # the base turns ~1e-5 rad: the beam's rate
    hand = 77.42 * W ** 2 * 10.0 ** 3 / (3 * 1.8045e9)
    assert df["sensor.beam.tip.disp.x"].to_numpy()[-1] == pytest.approx(hand, rel=0.05)


def test_the_override_is_a_boolean():
    sc = load_scenario(ROD)
    with pytest.raises(TypeError):
        Simulator(sc, inertial_loads="false")
