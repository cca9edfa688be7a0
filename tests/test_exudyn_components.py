"""Stage 1: Exudyn's Hurty-Craig-Bampton modes and ours are the same component model.

For the hub-plate plate (one interface) and a two-interface plate (x- and x+ faces) given to
``exudyn.FEM.FEMinterface`` as our nodes, M and K:

* fixed-interface frequencies agree to 1e-8 relative;
* the mode subspaces agree: ``span(ours)`` with ``ours = reduce_component(comp,
  keep_shapes=True).shapes`` (3N x (n_F + 6 m): fixed-interface modes and constraint modes,
  which include the rigid motions) against ``span(exudyn)`` with ``exudyn = [6 rigid motions,
  Exudyn's mode basis]`` (3N x (6 + 6 (m - 1) + n_F)). Computed in the mass inner product: both
  bases are made M-orthonormal (Cholesky of their Gram matrices), the singular values of
  ``Qa^T M Qb`` are the cosines of the principal angles (all > 0.9999, in fact 1 - O(1e-12));
  and every single mode of either set, projected M-orthogonally onto the other span, keeps
  more than 0.9999 of its M-norm squared (MAC with its best approximation).
* Exudyn's convention: every mode vanishes on the first (reference) boundary's nodes, so its
  floating frame is rigidly attached to that interface; the other spiders move rigidly.
"""
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("exudyn")

from sadacs.components import box_component, rigid_modes  # noqa: E402
from sadacs.craig_bampton import reduce_component  # noqa: E402
from sadacs.scenario import BoxComponent, Material, Patch, load_scenario  # noqa: E402

from reference.exudyn_model import (exudyn_basis_with_rigid, exudyn_component_modes,  # noqa: E402
                                    mass_subspace_comparison)

HUB_PLATE = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "hub-plate.toml"


@pytest.fixture(scope="module")
def one_interface_plate():
    sc = load_scenario(HUB_PLATE)
    return box_component("plate", sc.components["plate"], sc.materials["aluminium"])


@pytest.fixture(scope="module")
def two_interface_plate():
    spec = BoxComponent(shape="box", size=[2.0, 0.2, 0.02], corner=[0.0, -0.1, -0.01], divisions=[20, 2, 1],
                        element="hex27", material="aluminium", fixed_interface_modes=10,
                        interfaces={"root": Patch(face="x-"), "tip": Patch(face="x+")},
                        sensors={"mid": Patch(point=[1.0, 0.0, 0.0])})
    return box_component("strip", spec, Material(E=70e9, nu=0.33, rho=2700.0))


def check_same_model(comp, reference):
    rc = reduce_component(comp, keep_shapes=True)
    em = exudyn_component_modes(comp, reference=reference)
    # frequencies
    assert em.n_eigen == rc.n_fixed
    np.testing.assert_allclose(em.fixed_interface_hz, rc.fixed_interface_hz, rtol=1e-8, atol=0)
    # subspaces, in the mass inner product
    ours = rc.shapes
    theirs = exudyn_basis_with_rigid(em)
    assert ours.shape[1] == theirs.shape[1] == rc.n_fixed + 6 * len(comp.interfaces)
    cmp = mass_subspace_comparison(ours, theirs, comp.M)
    assert cmp["cosines"].min() > 0.9999, cmp["cosines"]
    assert cmp["mac_b_in_a"].min() > 0.9999, cmp["mac_b_in_a"]
    assert cmp["mac_a_in_b"].min() > 0.9999, cmp["mac_a_in_b"]
    # in fact identical to rounding
    assert cmp["max_angle_rad"] < 1e-7
    # Exudyn convention: zero on the reference spider, rigid on the others
    B = em.mode_basis
    ref_dofs = (3 * comp.interfaces[em.reference].nodes[:, None] + np.arange(3)).ravel()
    assert np.abs(B[ref_dofs]).max() <= 1e-12 * np.abs(B).max()
    for i, itf in enumerate(comp.interfaces):
        if i == em.reference:
            continue
        dofs = (3 * itf.nodes[:, None] + np.arange(3)).ravel()
        G = rigid_modes(comp.nodes[itf.nodes])
        coef, *_ = np.linalg.lstsq(G, B[dofs], rcond=None)
        assert np.abs(G @ coef - B[dofs]).max() <= 1e-9 * np.abs(B[dofs]).max()
    return rc, em, cmp


def test_one_interface_plate_same_model(one_interface_plate):
    rc, em, cmp = check_same_model(one_interface_plate, reference=0)
    assert em.n_static == 0                 # the only interface is the floating frame
    assert rc.fixed_interface_hz[0] == pytest.approx(4.165, rel=1e-3)


@pytest.mark.parametrize("reference", [0, 1])
def test_two_interface_plate_same_model(two_interface_plate, reference):
    rc, em, cmp = check_same_model(two_interface_plate, reference=reference)
    assert em.n_static == 6
    assert em.boundary_interfaces[0] == reference


def test_static_mode_convention(two_interface_plate):
    """Exudyn's static coordinates: translation +1, rotation with factor -1 (u = x_rel x theta)."""
    comp = two_interface_plate
    em = exudyn_component_modes(comp, reference=0)
    tip = comp.interfaces[1]
    dofs = (3 * tip.nodes[:, None] + np.arange(3)).ravel()
    centre = comp.nodes[tip.nodes].mean(axis=0)
    G = rigid_modes(comp.nodes[tip.nodes] - centre)       # [translations, theta x r]
    S = em.mode_basis[dofs, :6]
    np.testing.assert_allclose(S[:, :3], G[:, :3], atol=1e-12)
    np.testing.assert_allclose(S[:, 3:], -G[:, 3:], atol=1e-12)


def test_mass_subspace_comparison_detects_difference(one_interface_plate):
    """The comparison is not vacuous: dropping one fixed-interface mode from one side and
    replacing it by a higher one is seen."""
    comp = one_interface_plate
    rc = reduce_component(comp, keep_shapes=True)
    em = exudyn_component_modes(comp, n_modes=rc.n_fixed + 1)
    theirs = exudyn_basis_with_rigid(em)
    theirs = np.delete(theirs, 6 + 2, axis=1)             # drop Exudyn's 3rd mode, keep its 9th
    cmp = mass_subspace_comparison(rc.shapes, theirs, comp.M)
    # Not near 0: a fixed-interface mode is not M-orthogonal to the rigid motions (M_FC != 0),
    # so part of the missing mode is still represented. The 0.9999 thresholds catch it.
    assert cmp["cosines"].min() < 0.99
    assert cmp["mac_a_in_b"].min() < 0.9999
    assert cmp["mac_b_in_a"].min() < 0.9999


_MODES_IN_A_FRESH_PROCESS = r"""
import sys, numpy as np
from sadacs.scenario import load_scenario
from reference.exudyn_model import exudyn_component_modes, fe_components
sc = load_scenario("comparisons/scenarios/paper-tree-slew.toml", [], "ci")
m = exudyn_component_modes(fe_components(sc)["wing"])
np.save(sys.argv[1], np.asarray(m.fem.modeBasis["matrix"]))
"""


def test_the_reference_component_modes_are_the_same_in_every_process(tmp_path):
    """Exudyn's HCB modes come from scipy's eigsh, which without a start vector draws one from
    OS entropy: paper-tree-slew's ci wing had a mode of opposite sign from one process to the
    next, and the reference's outputs differed at its Newton tolerance. With the start seeded
    (``exudyn_model._seeded_eigsh``) two processes give the same basis bit for bit."""
    import subprocess
    import sys
    files = [tmp_path / f"b{i}.npy" for i in range(2)]
    for f in files:
        subprocess.run([sys.executable, "-c", _MODES_IN_A_FRESH_PROCESS, str(f)], check=True,
                       cwd=Path(__file__).resolve().parent.parent, capture_output=True)
    a, b = (np.load(f) for f in files)
    assert a.shape == b.shape and np.array_equal(a, b)
