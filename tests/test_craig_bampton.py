"""Craig-Bampton reduction (paper eqs 1-3): structure, exactness, rigid properties, cache."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from sadacs.components import box_component, rigid_modes, transport
from sadacs.craig_bampton import (load_reduced, reduce_cached, reduce_component, reduction_key)
from sadacs.scenario import BoxComponent, Material

AL = Material(E=70e9, nu=0.33, rho=2700.0)


def plate(n_modes=8, interfaces=None, divisions=(8, 1, 1), element="hex27", sensors=None):
    spec = BoxComponent(shape="box", size=[2.0, 0.2, 0.02], corner=[0.0, -0.1, -0.01],
                        divisions=list(divisions), element=element, material="al",
                        fixed_interface_modes=n_modes,
                        interfaces=interfaces or {"root": {"face": "x-"}},
                        sensors=sensors or {"tip": {"point": [2.0, 0.0, 0.0]}, "mid": {"point": [1.0, 0.1, 0.01]}})
    return box_component("plate", spec, AL)


def test_mass_properties_equal_analytic_box():
    # off-origin box so that the centre of mass and parallel-axis terms are exercised
    spec = BoxComponent(shape="box", size=[1.2, 0.3, 0.1], corner=[0.4, -0.5, 0.2], divisions=[4, 2, 1],
                        element="hex27", material="al", fixed_interface_modes=2,
                        interfaces={"a": {"face": "x-"}})
    rc = reduce_component(box_component("b", spec, AL))
    a, b, c = 1.2, 0.3, 0.1
    m = AL.rho * a * b * c
    assert rc.mass == pytest.approx(m, rel=1e-12)
    np.testing.assert_allclose(rc.com, [0.4 + 0.6, -0.5 + 0.15, 0.2 + 0.05], rtol=0, atol=1e-12)
    J = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(rc.inertia, J, rtol=0, atol=1e-10 * np.abs(J).max())


@pytest.mark.parametrize("n_if", [1, 2, 3])
def test_cb_structure(n_if):
    ifs = {"root": {"face": "x-"}, "tip": {"face": "x+"}, "mid": {"point": [1.0, 0.0, 0.0], "radius": 0.13}}
    comp = plate(6, dict(list(ifs.items())[:n_if]))
    rc = reduce_component(comp)
    nf = rc.n_fixed
    M, K = rc.M, rc.K
    scale = np.abs(K).max()
    np.testing.assert_allclose(M[:nf, :nf], np.eye(nf), atol=1e-10)
    Kff = K[:nf, :nf]
    assert np.abs(Kff - np.diag(np.diag(Kff))).max() <= 1e-10 * scale
    np.testing.assert_allclose(np.diag(Kff), rc.omega_fixed ** 2, rtol=1e-12)
    assert np.abs(K[:nf, nf:]).max() <= 1e-10 * scale
    Kcc = K[nf:, nf:]
    ev = np.linalg.eigvalsh(Kcc)
    n_zero = int(np.sum(np.abs(ev) <= 1e-9 * np.abs(ev).max())) if n_if > 1 else 6
    assert n_zero == 6   # exactly the six rigid motions
    if n_if == 1:
        # one interface: K_CC = 0 (to rounding of the FE stiffness it is condensed from)
        assert np.abs(Kcc).max() <= 1e-10 * abs(comp.K).max()
    assert np.all(np.linalg.eigvalsh(M) > 0)


def test_constraint_modes_reproduce_rigid_motion_exactly():
    comp = plate(4, {"root": {"face": "x-"}, "tip": {"face": "x+"}})
    rc = reduce_component(comp, keep_shapes=True)
    G = rigid_modes(comp.nodes)            # rigid fields about the origin
    for k in range(6):
        z = np.zeros(rc.n)
        for i, p in enumerate(rc.interface_points):
            z[rc.n_fixed + 6 * i: rc.n_fixed + 6 * i + 6] = transport(p)[:, k]
        # to the sparse solve's rounding (K_II condition ~1e10 for a thin plate)
        np.testing.assert_allclose(rc.shapes @ z, G[:, k], atol=1e-9 * max(1, np.abs(G[:, k]).max()))
        # sensors fit the rigid motion exactly at their points
        for s, pt in enumerate(rc.sensor_points):
            np.testing.assert_allclose(rc.sensor_maps[s] @ z, transport(pt)[:, k], atol=1e-8)


def test_cb_with_all_modes_is_exact_and_truncation_is_an_upper_bound():
    comp = plate(0, {"root": {"face": "x-"}, "tip": {"face": "x+"}}, divisions=(4, 1, 1))
    # exact reference: the FE model with the two spiders, no modal truncation
    full = reduce_component(plate(10_000, {"root": {"face": "x-"}, "tip": {"face": "x+"}}, divisions=(4, 1, 1)))
    lam_exact = sla.eigh(full.K, full.M, eigvals_only=True)[6:16]
    prev = None
    for nf in (2, 6, 12):
        rc = reduce_component(plate(nf, {"root": {"face": "x-"}, "tip": {"face": "x+"}}, divisions=(4, 1, 1)))
        lam = sla.eigh(rc.K, rc.M, eigvals_only=True)[6:16][: min(10, rc.n - 6)]
        k = len(lam)
        assert np.all(lam >= lam_exact[:k] * (1 - 1e-10))        # Rayleigh-Ritz: from above
        if prev is not None:
            assert np.all(lam[: len(prev)] <= prev * (1 + 1e-10))  # monotone in the mode count
        prev = lam
    assert comp.fixed_interface_modes == 0
    # the direct static-condensation + all-mode CB model equals the FE model with spiders
    from sadacs.craig_bampton import reduce_component as rcomp
    exact_fe = _spider_fe_eigs(plate(0, {"root": {"face": "x-"}, "tip": {"face": "x+"}}, divisions=(4, 1, 1)))
    # frequencies to 1e-7: dense eigh resolves eigenvalues to ~eps * lambda_max (~3e13 here)
    np.testing.assert_allclose(np.sqrt(lam_exact), np.sqrt(exact_fe[6:16]), rtol=1e-7)
    del rcomp


def _spider_fe_eigs(comp):
    """Independent path: eliminate the spider slave DOFs of the full FE model (dense)."""
    K, M = comp.K.toarray(), comp.M.toarray()
    ndof = K.shape[0]
    cols = []
    slave = np.zeros(ndof, bool)
    for itf in comp.interfaces:
        c = np.zeros((ndof, 6))
        for n in itf.nodes:
            x = comp.nodes[n] - itf.point
            c[3 * n:3 * n + 3, :3] = np.eye(3)
            c[3 * n:3 * n + 3, 3:] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]])
            slave[3 * n:3 * n + 3] = True
        cols.append(c)
    interior = np.flatnonzero(~slave)
    E = np.zeros((ndof, len(interior)))
    E[interior, np.arange(len(interior))] = 1.0
    T = np.hstack(cols + [E])
    return sla.eigh(T.T @ K @ T, T.T @ M @ T, eigvals_only=True)


def test_collinear_patch_is_refused():
    with pytest.raises(ValueError, match="collinear"):
        plate(2, {"root": {"face": "x-"}, "mid": {"point": [1.0, 0.0, 0.0], "radius": 0.06}})


def test_hex8i_and_hex27_components_agree():
    f27 = reduce_component(plate(3, divisions=(20, 1, 1))).fixed_interface_hz
    f8 = reduce_component(plate(3, divisions=(40, 2, 2), element="hex8i")).fixed_interface_hz
    np.testing.assert_allclose(f8, f27, rtol=0.01)
    # cantilever first bending near Euler-Bernoulli 4.113 Hz (3-D value ~1 % above)
    assert abs(f27[0] / 4.113 - 1) < 0.015


def test_cache_roundtrip_and_hit(tmp_path):
    comp = plate(5)
    stats = {}
    a = reduce_cached(comp, tmp_path, stats=stats)
    assert stats == {"reductions": 1}
    b = reduce_cached(comp, tmp_path, stats=stats)
    assert stats == {"reductions": 1, "cache_hits": 1}
    for f in ("M", "K", "omega_fixed", "interface_maps", "sensor_maps", "com", "inertia"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert a.sensor_names == b.sensor_names and a.mass == b.mass
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1
    load_reduced(files[0])  # loads with allow_pickle=False
    # a different mode count is a different key
    assert reduction_key(plate(6)) != reduction_key(comp)
    # a corrupt entry is recomputed, not trusted
    files[0].write_bytes(b"garbage")
    stats = {}
    c = reduce_cached(comp, tmp_path, stats=stats)
    assert stats == {"reductions": 1}
    np.testing.assert_array_equal(c.M, a.M)
