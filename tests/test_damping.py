"""The fast solver's damping models (sadacs.flexible.build_flexible, component_damping).

``damping_model = "system"``: every retained system mode gets ``modal_damping``. ``"components"``:
each flexible body's modes clamped at its reference interface get it (the damping the Exudyn
reference applies), and each system mode the diagonal of that damping,
``zeta_i = phi_i^T L^T C L phi_i / (2 omega_i)``. Identities: a body clamped to a hub too heavy to
move has system modes equal to its clamped modes, so every ratio is ``modal_damping``; no rigid
motion of a body is damped; the damping is linear in the ratio. (Against the reference in time:
tests/test_exudyn_transient.py::test_damping_like_the_reference_gives_its_residual_vibration.)
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sadacs.flexible import component_damping
from sadacs.modes import rigid_coordinates
from sadacs.scenario import load_scenario
from sadacs.simulate import Simulator

HUB_PLATE = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "hub-plate.toml"
CI = ["components.plate.divisions=[10,1,1]", "solver.cutoff_hz=1000", "solver.modal_damping=0.01"]


def sim(*sets):
    return Simulator(load_scenario(HUB_PLATE, [*CI, *sets]))


def test_clamped_to_an_immovable_hub_every_mode_gets_the_ratio():
    """Locked hinge, hub of 1e12 kg: the system modes are the plate's cantilever modes."""
    s = sim('solver.damping_model="components"', "loads=[]", "hinges.shoulder.free=[false,false,false]",
            "components.bus.mass=1e12", "components.bus.inertia=[[1e12,0,0],[0,1e12,0],[0,0,1e12]]")
    assert s.fb.r >= 5
    np.testing.assert_allclose(s.fb.zeta, 0.01, rtol=1e-6)


def test_system_model_gives_every_mode_the_ratio_and_components_differ_on_a_free_hinge():
    zs = sim('solver.damping_model="system"').fb.zeta
    zc = sim('solver.damping_model="components"').fb.zeta
    np.testing.assert_array_equal(zs, 0.01)
    # the pinned-free first mode: its deformation relative to the root frame is mostly the second
    # cantilever mode's, so in the clamped-mode model it is damped more (measured 2.75x at full size)
    assert zc[0] > 1.5 * zs[0]
    z2 = sim('solver.damping_model="components"', "solver.modal_damping=0.02").fb.zeta
    np.testing.assert_allclose(z2, 2 * zc, rtol=1e-12)


@pytest.mark.parametrize("scene", ["hub-plate", "paper-tree-slew"])
def test_no_rigid_motion_of_a_body_is_damped(scene):
    """Also on a body with three interfaces (paper-tree-slew's bus), whose other interfaces'
    coordinates are absolute: held out alone, its rigid motions were damped (|C G| 1478 of
    |C| 1787 before the relative coordinates)."""
    s = Simulator(load_scenario(HUB_PLATE.parent / f"{scene}.toml", ['solver.damping_model="components"',
                                                                     "solver.modal_damping=0.01"], "ci"))
    comps = s.system.comps
    C = component_damping(comps, s.system.reference_interface, 0.01)
    o = 0
    for c in comps:
        G = np.zeros((C.shape[0], 6))
        G[o:o + c.n] = rigid_coordinates(c)
        assert np.abs(C @ G).max() <= 1e-10 * max(np.abs(C).max(), 1.0)
        o += c.n
    assert np.abs(C).max() > 0
    # symmetric, positive semi-definite
    np.testing.assert_allclose(C, C.T, atol=1e-12 * np.abs(C).max())
    assert np.linalg.eigvalsh(C).min() > -1e-9 * np.abs(C).max()


def test_unknown_damping_model_is_refused():
    with pytest.raises(ValueError, match="damping_model"):
        load_scenario(HUB_PLATE, ['solver.damping_model="rayleigh"'])


def test_the_clamped_modes_are_the_reference_s_on_a_body_with_three_interfaces():
    """paper-tree-slew's bus (CI mesh; ports a, b, c): the damping rates of sadacs' clamped-at-
    reference model (the generalised eigenvalues of (C_b, M_b) on the kept coordinates,
    2 zeta w_k) are those of the reference's damping matrix (reference.exudyn_run: Exudyn's HCB
    basis with the floating frame on the same interface), a basis-free comparison. Clamping
    every interface instead (the fixed-interface modes alone) gives other rates."""
    pytest.importorskip("exudyn")
    import scipy.linalg as sla
    from reference.exudyn_model import exudyn_component_modes
    from reference.exudyn_run import _modal_damping_matrix
    from sadacs.system import build_system, fe_component
    path = HUB_PLATE.parent / "paper-tree-slew.toml"
    sc = load_scenario(path, [], "ci")
    system = build_system(sc)
    b = sc.body_index("bus")
    comp, ref = system.comps[b], system.reference_interface[b]
    C = component_damping((comp,), (ref,), 0.01)
    held = comp.n_fixed + 6 * ref + np.arange(6)
    keep = np.setdiff1d(np.arange(comp.n), held)
    ours = np.sort(sla.eigh(C[np.ix_(keep, keep)], comp.M[np.ix_(keep, keep)], eigvals_only=True))
    em = exudyn_component_modes(fe_component("bus", sc), ref)
    Phi = em.mode_basis
    D = _modal_damping_matrix(em, 0.01)
    Mr = Phi.T @ (em.fem.massMatrix @ Phi)
    theirs = np.sort(sla.eigh(D, 0.5 * (Mr + Mr.T), eigvals_only=True))
    n = min(len(ours), len(theirs))
    assert len(ours) == len(theirs) == comp.n - 6
    np.testing.assert_allclose(ours[-n:], theirs[-n:], rtol=1e-6, atol=1e-9 * theirs.max())
    fixed_only = 2 * 0.01 * np.sort(comp.omega_fixed)
    assert not np.allclose(np.sort(ours)[-len(fixed_only):], fixed_only, rtol=1e-3)
    # the whole form, not only its rates: map our coordinates relative to the held interface
    # (z_held = 0) to Exudyn's modal ones through the nodal shapes of both bases (the same
    # subspace), e = T z, and compare C with T^T D T
    shaped = build_system(sc, keep_shapes=True).comps[b]
    Psi = shaped.shapes[:, keep]
    T, *_ = np.linalg.lstsq(Phi, Psi, rcond=None)
    assert np.abs(Phi @ T - Psi).max() <= 1e-8 * np.abs(Psi).max()
    np.testing.assert_allclose(C[np.ix_(keep, keep)], T.T @ D @ T, atol=1e-7 * np.abs(D).max())
