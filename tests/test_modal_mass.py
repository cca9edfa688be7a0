"""Modal participation: component effective masses, system-mode participation, mode plots.

Identities, each checked against quantities computed independently of the tested code:

* Component (Craig-Bampton, all fixed-interface modes kept). The modes are M_II-normalised and
  complete, ``Phi^T M_II Phi = I`` with Phi square, so ``Phi Phi^T = M_II^-1``. The participation
  factors are ``L = Phi^T M_IR`` (``M_IR``: interior rows of the FE M times the rigid field of a
  unit motion at the interface; with the spider the constraint modes reproduce that field
  exactly). Hence ``sum_k L_k^T L_k = M_IR^T M_II^-1 M_IR`` and

      sum_k L_k^T L_k + (M_rr - M_IR^T M_II^-1 M_IR) = M_rr,

  the right-hand bracket (the boundary's residual mass) computed here with a sparse solve on the
  FE M, ``M_rr`` from the FE M and the rigid field: mass in the translations, inertia about the
  interface point in the rotations.
* System (merged model, all flexible modes). With ``R`` the removed rigid motions, the flexible
  modes and the M-orthonormalised ``R`` are a complete M-orthonormal basis:
  ``S S^T + R (R^T M R)^-1 R^T = M^-1``. For any r: ``sum_k (phi_k^T M r)^2 = r^T M r -
  r^T M R (R^T M R)^-1 R^T M r``; for any load b: ``sum_k (phi_k^T b)^2 = b^T M^-1 b -
  b^T R (R^T M R)^-1 R^T b`` and ``sum_k (phi_k^T b)^2 / omega_k^2 = b^T x`` with x the
  inertia-relief static response (saddle-point solve here).
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from sadacs.components import box_component, rigid_mass_matrix
from sadacs.craig_bampton import reduce_component
from sadacs.merge import merge
from sadacs.modes import (component_effective_mass, removed_rigid_columns, system_modes,
                          system_participation)
from sadacs.scenario import parse_scenario
from sadacs.system import build_system

AL = {"E": 70e9, "nu": 0.33, "rho": 2700.0}


def _box(size, div, ifs, n_modes=100_000, sensors=None):
    return {"shape": "box", "size": list(size), "corner": [0.0, -size[1] / 2, -size[2] / 2],
            "divisions": list(div), "element": "hex27", "material": "al",
            "fixed_interface_modes": n_modes, "interfaces": ifs, "sensors": sensors or {}}


def fe_component(size, div, ifs, n_modes=100_000):
    """A box component through the scenario path (parse_scenario clips the mode count to the
    interior DOFs: all fixed-interface modes)."""
    sc = parse_scenario({"name": "one-box", "materials": {"al": AL},
                         "components": {"c": _box(size, div, ifs, n_modes)},
                         "bodies": [{"name": "B", "component": "c"}]})
    return box_component("c", sc.components["c"], sc.materials["al"])


def rigid_field(nodes, point):
    """(3N, 6) nodal displacements of a unit rigid motion [u, theta] at ``point``."""
    G = np.zeros((3 * len(nodes), 6))
    for n, x in enumerate(np.asarray(nodes) - point):
        G[3 * n:3 * n + 3, :3] = np.eye(3)
        G[3 * n:3 * n + 3, 3:] = [[0, x[2], -x[1]], [-x[2], 0, x[0]], [x[1], -x[0], 0]]   # -skew(x)
    return G


ONE = {"root": {"face": "x-"}}
TWO = {"root": {"face": "x-"}, "tip": {"face": "x+"}}


@pytest.mark.parametrize("ifs, ref", [(ONE, 0), (TWO, 0), (TWO, 1)], ids=["one", "two-root", "two-tip"])
def test_all_modes_plus_boundary_residual_is_the_rigid_mass(ifs, ref):
    comp = fe_component([0.6, 0.3, 0.1], [3, 2, 1], ifs)
    rc = reduce_component(comp)
    slave = np.zeros(3 * comp.n_nodes, bool)
    for itf in comp.interfaces:
        slave[(3 * itf.nodes[:, None] + np.arange(3)).ravel()] = True
    interior = np.flatnonzero(~slave)
    assert rc.n_fixed == len(interior)                        # every fixed-interface mode kept

    em = component_effective_mass(rc, ref)
    p = comp.interfaces[ref].point
    assert em.interface == comp.interfaces[ref].name and np.allclose(em.point, p)

    # independent: FE rigid mass about p and the boundary's residual mass (sparse solve)
    M = comp.M.tocsr()
    Gf = rigid_field(comp.nodes, p)
    M_rr = Gf.T @ (M @ Gf)
    M_IR = M[interior] @ Gf
    M_II = M[interior][:, interior].tocsc()
    residual = M_rr - M_IR.T @ spla.splu(M_II).solve(M_IR)
    scale = np.sqrt(np.outer(np.diag(M_rr), np.diag(M_rr)))

    # the mass in the translations, the inertia about the interface point in the rotations
    mass = float(M.sum()) / 3.0                              # consistent mass: rows of a translation sum to m
    assert np.allclose(np.diag(M_rr)[:3], mass, rtol=1e-12)
    exact = rigid_mass_matrix(rc.mass, rc.com - p, rc.inertia)
    assert np.max(np.abs(M_rr - exact) / scale) < 1e-12

    total = em.L.T @ em.L + residual
    err = np.max(np.abs(total - M_rr) / scale)
    assert err < 1e-10, err
    diag_err = np.max(np.abs(em.effective.sum(axis=0) + np.diag(residual) - np.diag(M_rr)) / np.diag(M_rr))
    assert diag_err < 1e-10, diag_err
    # the function's own residual and fraction agree with the independent ones
    assert np.max(np.abs(em.residual - np.diag(residual)) / np.diag(M_rr)) < 1e-10
    assert np.allclose(em.fraction, 1 - np.diag(residual) / np.diag(M_rr), rtol=0, atol=1e-10)
    assert em.rigid_check < 1e-10
    assert np.allclose(em.cumulative[-1], em.fraction, rtol=0, atol=1e-12)
    # the boundary keeps a real share: neither nothing nor everything
    assert np.all(em.fraction[:3] > 0.5) and np.all(em.fraction < 1)


def test_cantilever_first_bending_mode_carries_the_euler_bernoulli_share():
    """Euler-Bernoulli cantilever: the first bending mode has 0.6131 of the mass, the second
    0.1883. A 1 m x 0.05 x 0.02 aluminium strip, 20 hex27 elements along, clamped at x-."""
    rc = reduce_component(fe_component([1.0, 0.05, 0.02], [20, 1, 1], ONE, n_modes=4))
    em = component_effective_mass(rc)
    frac = em.effective[:, :3] / em.total[:3]
    z_modes = np.flatnonzero(frac[:, 2] > 0.05)             # out-of-plane (thin direction) bending
    assert z_modes[0] == 0                                   # the lowest mode
    assert 0.605 < frac[0, 2] < 0.62 and abs(frac[0, 2] - 0.6131) < 0.005, frac[0]
    assert abs(frac[z_modes[1], 2] - 0.1883) < 0.005, frac[z_modes[1]]
    y_mode = int(np.argmax(frac[:, 1]))                      # in-plane bending
    assert abs(frac[y_mode, 1] - 0.6131) < 0.005
    assert frac[0, 0] < 1e-12 and frac[0, 1] < 1e-12       # plane symmetry: pure z bending
    # rotation about the clamp: most of the inertia (EB first mode: 0.9707 of m L^2 / 3)
    assert abs(em.effective[0, 4] / em.total[4] - 0.9707) < 0.01


def test_a_rigid_component_has_no_modes_and_keeps_its_mass_at_the_interface():
    sc = parse_scenario({
        "name": "r", "materials": {"al": AL},
        "components": {"bus": {"shape": "rigid", "mass": 300.0, "com": [0.1, 0.0, 0.0],
                               "inertia": [[50.0, 0, 0], [0, 40.0, 0], [0, 0, 30.0]],
                               "interfaces": {"port": {"point": [0.5, 0.2, 0.0]}}}},
        "bodies": [{"name": "hub", "component": "bus"}]})
    rc = build_system(sc, cache_dir=False).comps[0]
    em = component_effective_mass(rc)
    assert em.L.shape == (0, 6) and np.all(em.fraction == 0)
    assert np.allclose(em.M_rr, rigid_mass_matrix(300.0, np.array([0.1, 0, 0]) - [0.5, 0.2, 0.0],
                                                  np.diag([50.0, 40.0, 30.0])), rtol=1e-14, atol=1e-12)
    assert np.allclose(em.residual, em.total)


# --- system modes -------------------------------------------------------------------------------

def tree_scene(flexible_root: bool, n_modes=100_000, div=(2, 1, 1), cutoff=1e9):
    """root - A (two interfaces) - B; hinge root-A: one free axis with a spring (sprung, stays in
    the eigenproblem), hinge A-B: one free axis without (removed as a rigid motion)."""
    comps = {"a": _box([1.0, 0.1, 0.04], div, TWO, n_modes),
             "b": _box([0.8, 0.1, 0.02], div, ONE, n_modes, {"end": {"point": [0.8, 0.0, 0.0]}})}
    if flexible_root:
        comps["hub"] = _box([0.4, 0.3, 0.2], (1, 1, 1), {"port": {"face": "x+"}}, n_modes)
    else:
        comps["hub"] = {"shape": "rigid", "mass": 20.0, "com": [0.0, 0.0, 0.0],
                        "inertia": [[2.0, 0, 0], [0, 3.0, 0], [0, 0, 4.0]],
                        "interfaces": {"port": {"point": [0.4, 0.0, 0.0]}}}
    return parse_scenario({
        "name": "tree", "materials": {"al": AL}, "components": comps,
        "bodies": [{"name": "H", "component": "hub"}, {"name": "A", "component": "a"},
                   {"name": "B", "component": "b"}],
        "hinges": [{"name": "s", "inboard": "H.port", "outboard": "A.root", "sequence": "123",
                    "free": [False, True, False], "angles": [0.0, 0.3, 0.0], "stiffness": [0.0, 2.0e4, 0.0]},
                   {"name": "e", "inboard": "A.tip", "outboard": "B.root", "sequence": "321",
                    "free": [True, False, False], "angles": [0.4, 0.0, 0.2]}],
        "solver": {"cutoff_hz": cutoff}})


@pytest.mark.parametrize("flexible_root", [False, True], ids=["rigid-root", "flexible-root"])
def test_system_participation_over_all_modes(flexible_root):
    system = build_system(tree_scene(flexible_root), cache_dir=False)
    merged = merge(system, springs=True)
    modes = system_modes(merged, system)                     # every flexible mode
    assert modes.complete and modes.n_rigid == 7             # 6 free-floating + the unsprung axis
    nf = modes.shapes.shape[1]
    assert nf == merged.nx - modes.n_rigid
    sp_ = system_participation(merged, system, modes, count=nf)
    assert sp_.axes == ("s.axis2", "e.axis1")

    M = merged.M
    Rb = merged.rigid_basis
    cols = removed_rigid_columns(merged, system, modes)
    assert cols == [0, 1, 2, 3, 4, 5, 7]                     # e.axis1 (global free axis 1) removed
    R = Rb[:, cols]
    MR = M @ R
    P = MR @ np.linalg.solve(R.T @ MR, MR.T)                  # M R (R^T M R)^-1 R^T M

    # momentum participation: sum_k Gamma^2 = r^T M r - what the removed rigid motions carry
    Gam = np.hstack([sp_.root, sp_.gimbal])                   # (nf, 6 + n_free), rigid_basis order
    tot = np.einsum("ij,ij->j", Rb, M @ Rb)
    rig = np.einsum("ij,ij->j", Rb, P @ Rb)
    lhs = (Gam ** 2).sum(axis=0)
    assert np.allclose(lhs, tot - rig, rtol=0, atol=1e-9 * tot.max()), (lhs, tot - rig)
    assert np.allclose(np.concatenate([sp_.root_total, sp_.gimbal_total]), tot, rtol=1e-12)
    assert np.allclose(np.concatenate([sp_.root_rigid, sp_.gimbal_rigid]), rig, rtol=1e-9, atol=1e-12 * tot.max())
    # removed motions: no momentum in any flexible mode; the sprung axis: a real effective inertia
    assert np.max(np.abs(Gam[:, cols])) < 1e-7 * np.sqrt(tot.max())
    sprung = sp_.gimbal_effective[:, 0]
    assert sprung.sum() > 0.05 * sp_.gimbal_total[0]
    assert np.isclose(sprung.sum(), sp_.gimbal_total[0] - sp_.gimbal_rigid[0], rtol=1e-8)

    # gains: complete basis, S S^T + R (R^T M R)^-1 R^T = M^-1, on the load directions b
    B = np.zeros((merged.nx, system.n_free + 6))
    B[merged.theta_index, np.arange(system.n_free)] = 1.0
    root = system.order[0]
    c = system.comps[root]
    if c.rigid:
        A = np.eye(6)
    else:        # motion at the root origin = transport(-p) @ interface motion: [I, skew(p)]
        p = c.interface_points[0]
        A = np.eye(6)
        A[:3, 3:] = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
        A = A @ c.interface_maps[0]
    B[:, system.n_free:] = merged.L[root].T @ A.T
    gain = np.hstack([sp_.gimbal_gain, sp_.root_gain])
    assert np.allclose(gain, modes.shapes.T @ B, rtol=1e-12, atol=0)
    Minv_B = np.linalg.solve(M, B)
    RB = R.T @ B
    want = np.einsum("ij,ij->j", B, Minv_B) - np.einsum("ij,ij->j", RB, np.linalg.solve(R.T @ MR, RB))
    got = (gain ** 2).sum(axis=0)
    assert np.allclose(got, want, rtol=1e-8, atol=1e-10 * np.abs(want).max()), (got, want)

    # collocated static flexibility (inertia relief): saddle point [K M R; (M R)^T 0]
    n_r = R.shape[1]
    Ksad = np.block([[merged.K, MR], [MR.T, np.zeros((n_r, n_r))]])
    X = np.linalg.solve(Ksad, np.vstack([B, np.zeros((n_r, B.shape[1]))]))[:merged.nx]
    static = np.einsum("ij,ij->j", B, X)
    got = (gain ** 2 / modes.omega[:, None] ** 2).sum(axis=0)
    assert np.allclose(got, static, rtol=1e-8), (got, static)
    assert np.allclose(np.concatenate([sp_.gimbal_static, sp_.root_static]), static, rtol=1e-8)
    frac = np.hstack([sp_.gimbal_flexibility, sp_.root_flexibility]).sum(axis=0)
    assert np.allclose(frac[static > 1e-12 * static.max()], 1.0, rtol=0, atol=1e-6)

    # retained modes only (the default): a prefix of the same numbers
    part = system_participation(merged, system, system_modes(merged, system, cutoff_hz=200.0))
    r = len(part.hz)
    assert 0 < r < nf
    assert np.allclose(np.abs(part.gimbal_gain), np.abs(sp_.gimbal_gain[:r]), rtol=1e-6, atol=1e-12)


# --- the command ----------------------------------------------------------------------------------

TINY = """
name = "tiny"
[materials.al]
E = 70e9
nu = 0.33
rho = 2700.0
[components.plate]
shape = "box"
size = [1.0, 0.1, 0.02]
corner = [0.0, -0.05, -0.01]
divisions = [3, 1, 1]
element = "hex27"
material = "al"
fixed_interface_modes = 4
interfaces.root = { face = "x-" }
sensors.tip = { point = [1.0, 0.0, 0.0] }
[components.bus]
shape = "rigid"
mass = 50.0
inertia = [[5.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 5.0]]
interfaces.port = { point = [0.3, 0.0, 0.0] }
[[bodies]]
name = "hub"
component = "bus"
[[bodies]]
name = "panel"
component = "plate"
[[hinges]]
name = "shoulder"
inboard = "hub.port"
outboard = "panel.root"
free = [false, true, false]
[solver]
duration = 1.0
retained_modes = 2
"""


def test_modes_command_json_text_and_plots(tmp_path, capsys):
    from sadacs.cli import main
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    plots = tmp_path / "plots"
    common = ["--cache-dir", str(tmp_path / "cache")]
    assert main(["modes", str(f), "--json", "--plot", str(plots), *common]) == 0
    d = json.loads(capsys.readouterr().out)
    plate = d["components"]["plate"]
    for key in ("nodes", "mass", "com", "inertia", "fixed_interface_hz", "rigid", "coordinates"):
        assert key in plate
    em = plate["effective_mass"]
    assert em["interface"] == "root" and len(em["hz"]) == 4 == len(em["translation"]) == len(em["rotation"])
    assert np.allclose(em["hz"], plate["fixed_interface_hz"])
    assert len(em["fraction"]) == 6 and len(em["residual"]) == 6
    # kept + residual = the reduced model's rigid mass, which on this thin plate matches the FE
    # mass to ~1e-8 only (the constraint modes' rounding: see EffectiveMass.rigid_check)
    assert np.allclose(np.sum(em["translation"], axis=0) + np.array(em["residual"][:3]), plate["mass"], rtol=1e-10)
    assert 0.55 < em["fraction"][2] < 1.0                  # the first bending mode alone: ~0.61
    assert d["components"]["bus"]["effective_mass"]["hz"] == []
    s = d["system"]
    for key in ("rigid_modes", "flexible_hz", "retained", "merged_coordinates", "angles"):
        assert key in s
    assert s["retained"] == 2 and len(s["participation"]) == 2
    m0 = s["participation"][0]
    assert np.isclose(m0["hz"], s["flexible_hz"][0])
    assert set(m0["gimbal"]) == {"shoulder.axis2"} and len(m0["root"]) == 6
    assert abs(m0["gimbal"]["shoulder.axis2"]) < 1e-6        # unsprung axis: no momentum
    assert abs(m0["gimbal_gain"]["shoulder.axis2"]) > 0
    assert 0 < s["participation_kept"]["gimbal_flexibility"]["shoulder.axis2"] <= 1 + 1e-9
    files = sorted(plots.glob("mode_*.png"))
    assert [p.name for p in files] == ["mode_01.png", "mode_02.png"]
    assert d["plots"] == [str(p) for p in files]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000 for p in files)

    assert main(["modes", str(f), *common]) == 0
    out = capsys.readouterr().out
    assert "effective mass kept about root" in out and "participation" in out and "mode  2" in out

    bad = tmp_path / "file.txt"
    bad.write_text("x")
    assert main(["modes", str(f), "--plot", str(bad), *common]) == 2
