"""Components from users' FE models (``shape = "matrices"``, ``"craig_bampton"``, lumped masses).

The structures here are not our solid elements: a 3D Euler-Bernoulli frame model (cubic Hermite
bending, linear axial and torsion, consistent mass) assembled in this file, written as Matrix
Market files with a node table, so that the import path is checked against the analytic beam.
"""
from __future__ import annotations

import textwrap

import numpy as np
import pytest
import scipy.io
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import brentq

from sadacs.components import rigid_modes
from sadacs.scenario import load_scenario
from sadacs.system import build_system, fe_component

E, NU, RHO = 70e9, 0.33, 2700.0
L, B, H = 2.0, 0.2, 0.02                 # the hub-plate strip: length, width (y), thickness (z)
A, IY, IZ = B * H, B * H**3 / 12, H * B**3 / 12
# Saint-Venant torsion constant of a thin rectangle (series to 1e-6), polar moment of area
JT = B * H**3 / 3 * (1 - 192 * H / (np.pi**5 * B) * sum(np.tanh((2 * k + 1) * np.pi * B / (2 * H)) / (2 * k + 1)**5
                                                   for k in range(20)))
IP = IY + IZ
BETA_L = (1.875104068711961, 4.694091132974175, 7.854757438237613)   # clamped-free roots


def frame_beam(n_el: int, length: float = L):
    """Nodes (n, 3) and M, K (6n, 6n) of a straight frame along x, DOF ux uy uz rx ry rz per node.
    Bending in x-y: (uy, rz), rz = duy/dx; in x-z: (uz, ry), ry = -duz/dx."""
    h = length / n_el
    n = n_el + 1
    G = E / (2 * (1 + NU))
    ke = np.zeros((12, 12))
    me = np.zeros((12, 12))

    def put(mat, dofs, blk):
        mat[np.ix_(dofs, dofs)] += blk

    bar = np.array([[1, -1], [-1, 1]])
    put(ke, [0, 6], E * A / h * bar)
    put(ke, [3, 9], G * JT / h * bar)
    put(me, [0, 6], RHO * A * h / 6 * np.array([[2, 1], [1, 2]]))
    put(me, [3, 9], RHO * IP * h / 6 * np.array([[2, 1], [1, 2]]))
    kb = np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                   [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]) / h**3
    mb = RHO * A * h / 420 * np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                                       [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]])
    put(ke, [1, 5, 7, 11], E * IZ * kb)
    put(me, [1, 5, 7, 11], mb)
    flip = np.diag([1, -1, 1, -1])                      # ry = -duz/dx
    put(ke, [2, 4, 8, 10], E * IY * flip @ kb @ flip)
    put(me, [2, 4, 8, 10], flip @ mb @ flip)
    rows, cols, kv, mv = [], [], [], []
    for e in range(n_el):
        dofs = np.r_[6 * e:6 * e + 12]
        r, c = np.meshgrid(dofs, dofs, indexing="ij")
        rows.append(r.ravel()), cols.append(c.ravel()), kv.append(ke.ravel()), mv.append(me.ravel())
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    K = sp.csr_matrix((np.concatenate(kv), (rows, cols)), shape=(6 * n, 6 * n))
    M = sp.csr_matrix((np.concatenate(mv), (rows, cols)), shape=(6 * n, 6 * n))
    nodes = np.zeros((n, 3))
    nodes[:, 0] = np.linspace(0.0, length, n)
    return nodes, M, K


def write_model(folder, nodes, M, K, ids=None, tag="beam"):
    ids = np.arange(1, len(nodes) + 1) if ids is None else ids
    for label, A in (("M", M), ("K", K)):
        A = sp.csr_matrix(A)
        sym = "symmetric" if abs(A - A.T).max() == 0 else "general"    # an asymmetric test model stays so
        scipy.io.mmwrite(folder / f"{tag}_{label}.mtx", sp.coo_matrix(A), symmetry=sym, precision=17)
    with open(folder / f"{tag}_nodes.csv", "w") as f:
        f.write("id,x,y,z\n")
        for i, x in zip(ids, nodes):
            f.write(f"{int(i)},{float(x[0])!r},{float(x[1])!r},{float(x[2])!r}\n")


def beam_scenario(folder, n_nodes: int, modes: int = 8, extra: str = "", dofs: int = 6, tag: str = "beam",
                  interface: str = "{ node = 1 }"):
    text = textwrap.dedent(f"""\
        name = "imported-strip"
        [components.strip]
        shape = "matrices"
        mass = "{tag}_M.mtx"
        stiffness = "{tag}_K.mtx"
        nodes = "{tag}_nodes.csv"
        dofs_per_node = {dofs}
        fixed_interface_modes = {modes}
        interfaces.root = {interface}
        sensors.tip = {{ node = {n_nodes} }}
        """) + extra + textwrap.dedent("""
        [[bodies]]
        name = "strip"
        component = "strip"
        [solver]
        duration = 0.1
        step = 0.01
        """)
    path = folder / "scene.toml"
    path.write_text(text)
    return path


def clamped_hz(M, K, clamp_dofs, k):
    """The k lowest clamped frequencies (Hz), dense, inverse form (M x = K x / omega^2)."""
    keep = np.setdiff1d(np.arange(M.shape[0]), clamp_dofs)
    n = len(keep)
    mu = sla.eigh(M[keep][:, keep].toarray(), K[keep][:, keep].toarray(), eigvals_only=True,
                  subset_by_index=(n - k, n - 1))
    return np.sqrt(1.0 / mu[::-1]) / (2 * np.pi)


def bending_hz(beta_l, inertia, length=L):
    return beta_l**2 / (2 * np.pi) * np.sqrt(E * inertia / (RHO * A * length**4))


@pytest.fixture(scope="module")
def beam100(tmp_path_factory):
    folder = tmp_path_factory.mktemp("beam")
    nodes, M, K = frame_beam(100)
    write_model(folder, nodes, M, K)
    return folder, nodes, M, K


def test_matrices_strip_clamped_frequencies_and_mass(beam100):
    """The imported strip's fixed-interface (cantilever) frequencies equal its FE model's clamped
    ones (1e-9) and the analytic Euler-Bernoulli ones (1e-6); its mass and inertia are exact."""
    folder, nodes, M, K = beam100
    sc = load_scenario(beam_scenario(folder, len(nodes), modes=8))
    rc = build_system(sc, cache_dir=False).comps[0]
    own = clamped_hz(M, K, np.arange(6), 8)
    assert np.allclose(rc.fixed_interface_hz, own, rtol=1e-9, atol=0)
    for bl in BETA_L:                   # out-of-plane bending, EI_y: each analytic root appears
        f = bending_hz(bl, IY)
        assert np.min(np.abs(rc.fixed_interface_hz - f)) / f < 1e-6, (bl, f)
    f_inplane = bending_hz(BETA_L[0], IZ)
    assert np.min(np.abs(rc.fixed_interface_hz - f_inplane)) / f_inplane < 1e-6
    assert rc.mass == pytest.approx(RHO * A * L, rel=1e-13)
    assert np.allclose(rc.com, [L / 2, 0, 0], atol=1e-13)
    # inertia about the centre: slender-beam translation part plus the cross-section's polar
    # (torsion) term, which the frame model carries on the rotational DOF
    Jyy = RHO * A * L**3 / 12
    assert rc.inertia[1, 1] == pytest.approx(Jyy, rel=1e-12)
    assert rc.inertia[0, 0] == pytest.approx(RHO * IP * L, rel=1e-12)


def test_lumped_tip_mass_matches_the_transcendental_frequency_equation(beam100):
    """A point mass m_t at the tip of a cantilever: 1 + cos l cosh l + mu l (cos l sinh l -
    sin l cosh l) = 0, mu = m_t / (rho A L), l = beta L (shear at the tip = tip inertia)."""
    folder, nodes, M, K = beam100
    mt = 0.5 * RHO * A * L
    extra = f'masses = [{{ point = [{L}, 0.0, 0.0], mass = {mt}, node = {len(nodes)} }}]\n'
    sc = load_scenario(beam_scenario(folder, len(nodes), modes=4, extra=extra))
    rc = build_system(sc, cache_dir=False).comps[0]
    mu = mt / (RHO * A * L)
    g = lambda lam: 1 + np.cos(lam) * np.cosh(lam) + mu * lam * (np.cos(lam) * np.sinh(lam) - np.sin(lam) * np.cosh(lam))
    lam1 = brentq(g, 0.5, BETA_L[0])
    f1 = bending_hz(lam1, IY)
    assert rc.fixed_interface_hz[0] == pytest.approx(f1, rel=1e-6)
    assert rc.mass == pytest.approx(RHO * A * L + mt, rel=1e-13)
    assert rc.com[0] == pytest.approx((RHO * A * L * L / 2 + mt * L) / (RHO * A * L + mt), rel=1e-13)


def plate_matrices_toml(modes: int, extra: str = "") -> str:
    """The hub-plate's plate as a ``shape = "matrices"`` component (files ``plate_*`` written by
    :func:`write_model` with ``tag="plate"``), the box's patches, 3 DOF per node."""
    return textwrap.dedent(f"""\
        [components.plate]
        shape = "matrices"
        mass = "plate_M.mtx"
        stiffness = "plate_K.mtx"
        nodes = "plate_nodes.csv"
        dofs_per_node = 3
        fixed_interface_modes = {modes}
        interfaces.root = {{ face = "x-" }}
        sensors.tip = {{ point = [2.0, 0.0, 0.0] }}
        sensors.mid = {{ point = [1.0, 0.0, 0.0] }}
        """) + extra


def test_three_dof_matrices_equal_the_box_component(tmp_path):
    """Our own hex27 plate written as Matrix Market (3 DOF per node) and read back with the same
    patches gives the box component's reduction (frequencies and maps to rounding)."""
    box = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci")
    comp = fe_component("plate", box)
    write_model(tmp_path, comp.nodes, comp.M, comp.K, tag="plate")
    spec = box.components["plate"]
    text = 'name = "plate-matrices"\n' + plate_matrices_toml(spec.fixed_interface_modes) + textwrap.dedent("""\
        [[bodies]]
        name = "panel"
        component = "plate"
        """)
    (tmp_path / "s.toml").write_text(text)
    imp = build_system(load_scenario(tmp_path / "s.toml"), cache_dir=False).comps[0]
    ref = build_system(box, cache_dir=False).comps[box.body_index("panel")]
    assert np.allclose(imp.omega_fixed, ref.omega_fixed, rtol=1e-10)
    # the same values in different sparsity layouts (other LU orders): equal to rounding
    # (measured 2.5e-14 of max |M|; 6e-8 before the constraint modes' rigid identity was restored)
    assert np.allclose(imp.M, ref.M, atol=1e-10 * np.abs(ref.M).max())
    assert np.allclose(imp.interface_points, ref.interface_points, atol=1e-12)
    # sensors: the box takes the nearest node and its elements' nodes; the import finds the same
    # neighbourhood from K's sparsity
    assert np.allclose(imp.sensor_maps, ref.sensor_maps, atol=1e-10 * np.abs(ref.sensor_maps).max())


def test_swapped_solid_matrices_are_refused_as_a_singular_mass(tmp_path):
    """The plate's hex27 M and K written the wrong way round are refused as a mass matrix that is
    not positive definite, with the hint. (K's six rigid motions give pivots of rounding size;
    where they came out positive, a sign test of the pivots let them through to a LAPACK error
    in the first eigensolution: a user's solid model did. Their size is now compared with the
    diagonal too.)"""
    box = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci")
    comp = fe_component("plate", box)
    write_model(tmp_path, comp.nodes, comp.K, comp.M, tag="plate")           # swapped
    text = 'name = "plate-swapped"\n' + plate_matrices_toml(4) + '[[bodies]]\nname = "panel"\ncomponent = "plate"\n'
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(ValueError, match=r"plate.mass: M is .*given the other way round"):
        build_system(load_scenario(tmp_path / "s.toml"), cache_dir=False)


@pytest.mark.parametrize("case, message", [
    ("unsymmetric", "not symmetric"),
    ("lumped_no_rotary", "not positive definite"),
    ("swapped", "mass: M is singular.*other way round"),
    ("singular_to_rounding", r"mass: M is singular to rounding \(6 pivot"),
    ("grounded", "grounded"),
    ("mechanism", "mechanism"),
    ("wrong_coordinates", "not in K's null space"),
    ("size", "need"),
    ("duplicate_ids", "more than once"),
    ("missing_node", "no node with id"),
    ("three_dof_node_interface", "cannot carry"),
])
def test_bad_models_are_refused_with_the_reason(tmp_path, case, message):
    nodes, M, K = frame_beam(10)
    ids = None
    n = len(nodes)
    interface = "{ node = 1 }"
    dofs = 6
    if case == "unsymmetric":
        K = K.tolil()
        K[7, 8] += 1e-3 * abs(K).max()
    elif case == "lumped_no_rotary":
        d = np.zeros(6 * n)
        d[0::6] = d[1::6] = d[2::6] = RHO * A * L / n
        M = sp.diags(d)
    elif case == "swapped":            # the mass and stiffness files given the other way round
        M, K = K, M
    elif case == "singular_to_rounding":   # K as M, its rigid motions' pivots positive rounding
        M, K = K + 1e-13 * sp.diags(K.diagonal()), M
    elif case == "grounded":
        K = K.tolil()
        K[2, 2] += 1e3
    elif case == "mechanism":          # two beams side by side, not connected
        n2 = nodes.copy()
        n2[:, 1] += 1.0
        nodes = np.vstack([nodes, n2])
        M, K = sp.block_diag([M, M]), sp.block_diag([K, K])
        n = len(nodes)
    elif case == "wrong_coordinates":  # the node table's x turned into y
        nodes = nodes[:, [1, 0, 2]]
    elif case == "size":
        M = M[:-6, :-6]
    elif case == "duplicate_ids":
        ids = np.arange(1, n + 1)
        ids[3] = ids[4]
    elif case == "missing_node":
        interface = "{ node = 999 }"
    elif case == "three_dof_node_interface":
        keep = np.flatnonzero(np.arange(6 * n) % 6 < 3)
        M, K = sp.csr_matrix(M)[keep][:, keep], sp.csr_matrix(K)[keep][:, keep]
        dofs = 3
        # a 3-dof frame has no bending stiffness left: only the refusal of the interface is tested
    write_model(tmp_path, nodes, sp.csr_matrix(M), sp.csr_matrix(K), ids)
    sc = load_scenario(beam_scenario(tmp_path, min(n, 11), modes=2, dofs=dofs, interface=interface))
    with pytest.raises(ValueError, match=message):
        if case == "three_dof_node_interface":
            # the matrices would be refused too (a 3-dof frame is a mechanism): patch first
            from sadacs.components import _imported_patch
            from sadacs.fe_import import read_matrices
            fe_model = read_matrices(sc.components["strip"], "components.strip")
            _imported_patch(fe_model, sc.components["strip"].interfaces["root"], "components.strip.interfaces.root", True)
        else:
            build_system(sc, cache_dir=False)


def test_rigid_modes_of_six_dof_nodes_are_in_the_frame_null_space():
    nodes, M, K = frame_beam(7)
    G = rigid_modes(nodes, 6)
    assert np.abs(K @ G).max() < 1e-9 * abs(K).max()


def _system_hz(sc):
    from sadacs.merge import merge
    from sadacs.modes import system_modes
    system = build_system(sc, cache_dir=False)
    merged = merge(system, system.initial_angles(), springs=True)
    return system, system_modes(merged, system).hz


def test_delivered_craig_bampton_model_reproduces_the_component(tmp_path):
    """Our own reduction of the hub-plate's plate, delivered as a structures team would (boundary
    first, modal coordinates neither normalised nor decoupled: an arbitrary invertible mix, plus an
    output transformation matrix), gives the scene's system modes to 1e-8 and the same sensor
    maps."""
    box = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci")
    system, hz_box = _system_hz(box)
    rc = system.comps[box.body_index("panel")]
    nf, n = rc.n_fixed, rc.n
    rng = np.random.default_rng(7)
    S = np.eye(nf) + 0.3 * rng.standard_normal((nf, nf))        # a non-orthogonal modal change
    T = sla.block_diag(S, np.eye(n - nf))
    order = np.r_[nf:n, 0:nf]                                   # boundary first
    Md, Kd = (T.T @ rc.M @ T)[np.ix_(order, order)], (T.T @ rc.K @ T)[np.ix_(order, order)]
    O = (rc.sensor_maps.reshape(-1, n) @ T)[:, order]
    scipy.io.mmwrite(tmp_path / "cb_M.mtx", Md, precision=17)
    scipy.io.mmwrite(tmp_path / "cb_K.mtx", Kd, precision=17)
    scipy.io.mmwrite(tmp_path / "cb_otm.mtx", O, precision=17)
    raw = box.model_dump()
    raw["components"]["plate"] = {
        "shape": "craig_bampton", "mass": str(tmp_path / "cb_M.mtx"), "stiffness": str(tmp_path / "cb_K.mtx"),
        "output": str(tmp_path / "cb_otm.mtx"),
        "interfaces": {"root": {"point": rc.interface_points[0].tolist()}},
        "sensors": {nm: {"point": p.tolist()} for nm, p in zip(rc.sensor_names, rc.sensor_points)}}
    from sadacs.scenario import parse_scenario
    cb = parse_scenario(raw)
    system_cb, hz_cb = _system_hz(cb)
    assert len(hz_cb) == len(hz_box)
    assert np.allclose(hz_cb, hz_box, rtol=1e-8, atol=0)
    rc_cb = system_cb.comps[cb.body_index("panel")]
    assert np.allclose(rc_cb.omega_fixed, rc.omega_fixed, rtol=1e-10)
    # mass properties: from the boundary block here, from the full M there
    assert rc_cb.mass == pytest.approx(rc.mass, rel=1e-12)
    assert np.allclose(rc_cb.inertia, rc.inertia, rtol=1e-12, atol=1e-12)
    # sensor maps agree up to the sign of each fixed-interface mode
    sign = np.sign(np.einsum("ij,ij->i", rc_cb.M[:nf, nf:], rc.M[:nf, nf:]) + 1e-300)
    smap = rc_cb.sensor_maps.copy()
    smap[:, :, :nf] *= sign
    assert np.allclose(smap, rc.sensor_maps, atol=1e-8 * np.abs(rc.sensor_maps).max())
    # the inertial loads know only its rigid columns (no nodes): a run with them says so
    from sadacs.inertial import inertial_warnings
    assert any("'panel'" in w and "delivered" in w for w in inertial_warnings(system_cb))
    assert not any("delivered" in w for w in inertial_warnings(system))
    # truncation keeps the lowest modes
    raw["components"]["plate"]["fixed_interface_modes"] = 3
    rc3 = build_system(parse_scenario(raw), cache_dir=False).comps[cb.body_index("panel")]
    assert np.allclose(rc3.omega_fixed, rc.omega_fixed[:3], rtol=1e-10)


@pytest.mark.parametrize("case, message", [
    ("coupled", "not a Craig-Bampton model"),
    ("grounded", "does not annihilate"),
    ("no_output", "needs an output transformation"),
    ("too_many", "has 8 modal coordinates"),
])
def test_bad_delivered_models_are_refused(tmp_path, case, message):
    box = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci")
    rc = build_system(box, cache_dir=False).comps[box.body_index("panel")]
    nf, n = rc.n_fixed, rc.n
    order = np.r_[nf:n, 0:nf]
    Md, Kd = rc.M[np.ix_(order, order)].copy(), rc.K[np.ix_(order, order)].copy()
    spec = {"shape": "craig_bampton", "mass": str(tmp_path / "M.mtx"), "stiffness": str(tmp_path / "K.mtx"),
            "output": str(tmp_path / "O.mtx"), "interfaces": {"root": {"point": [0.0, 0.0, 0.0]}},
            "sensors": {"tip": {"point": rc.sensor_points[0].tolist()}}}
    O = rc.sensor_maps[0][:, order]
    if case == "coupled":
        Kd[0, 7] = Kd[7, 0] = 1e-2 * np.abs(Kd).max()
    elif case == "grounded":
        Kd[2, 2] += 1e-3 * np.abs(Kd).max()
    elif case == "no_output":
        del spec["output"]
    elif case == "too_many":
        spec["fixed_interface_modes"] = 9
    scipy.io.mmwrite(tmp_path / "M.mtx", Md, precision=17)
    scipy.io.mmwrite(tmp_path / "K.mtx", Kd, precision=17)
    scipy.io.mmwrite(tmp_path / "O.mtx", O, precision=17)
    raw = box.model_dump()
    raw["components"]["plate"] = spec
    from sadacs.scenario import parse_scenario
    with pytest.raises(ValueError, match=message):
        build_system(parse_scenario(raw), cache_dir=False)


def test_the_strip_through_nastran_op4_gives_the_same_numbers(beam100, tmp_path):
    """The same Euler-Bernoulli strip as a NASTRAN model (GRIDs in a BDF, MGG/KGG in an ascii OP4,
    both written with pyNastran), loaded as ``shape = "nastran"``: the same fixed-interface
    frequencies and mass as through Matrix Market."""
    pytest.importorskip("pyNastran")
    from sadacs.nastran import _pynastran
    _pynastran()
    from pyNastran.bdf.bdf import BDF
    from pyNastran.op4.op4 import write_op4
    folder, nodes, M, K = beam100
    model = BDF(debug=None)
    for i, x in enumerate(nodes):
        model.add_grid(i + 1, [float(v) for v in x])
    model.write_bdf(str(tmp_path / "strip.bdf"), size=16, is_double=False)
    write_op4(str(tmp_path / "strip.op4"), {"MGG": (6, M.toarray()), "KGG": (6, K.toarray())}, is_binary=False)
    text = textwrap.dedent(f"""\
        name = "nastran-strip"
        [components.strip]
        shape = "nastran"
        bdf = "strip.bdf"
        op4 = "strip.op4"
        fixed_interface_modes = 8
        interfaces.root = {{ node = 1 }}
        sensors.tip = {{ node = {len(nodes)} }}
        [[bodies]]
        name = "strip"
        component = "strip"
        """)
    (tmp_path / "n.toml").write_text(text)
    rc_n = build_system(load_scenario(tmp_path / "n.toml"), cache_dir=False).comps[0]
    rc_m = build_system(load_scenario(beam_scenario(folder, len(nodes), modes=8)), cache_dir=False).comps[0]
    assert np.allclose(rc_n.fixed_interface_hz, rc_m.fixed_interface_hz, rtol=1e-12)
    assert rc_n.mass == pytest.approx(rc_m.mass, rel=1e-14)
    assert np.allclose(rc_n.sensor_maps, rc_m.sensor_maps, atol=1e-12 * np.abs(rc_m.sensor_maps).max())


def test_lumped_masses_on_a_box_add_exact_mass_properties():
    """Two lumped masses on the hub-plate's plate (one with rotary inertia): the component's mass,
    centre of mass and inertia are the plate's plus the point masses', exactly (parallel axes)."""
    from sadacs.components import rigid_mass_matrix, mass_properties_from_rigid_mass
    base = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci")
    J = [[0.01, 0.002, 0.0], [0.002, 0.02, 0.0], [0.0, 0.0, 0.03]]
    sc = load_scenario("comparisons/scenarios/hub-plate.toml", variant="ci", overrides=[
        f"components.plate.masses=[{{point=[1.5,0.05,0.0],mass=2.0,inertia={J}}},"
        f"{{point=[0.7,0.0,0.01],mass=0.8,radius=0.15}}]"])
    p0 = build_system(base, cache_dir=False).comps[1]
    p1 = build_system(sc, cache_dir=False).comps[1]
    M6 = (rigid_mass_matrix(p0.mass, p0.com, p0.inertia) + rigid_mass_matrix(2.0, [1.5, 0.05, 0.0], J)
          + rigid_mass_matrix(0.8, [0.7, 0.0, 0.01], np.zeros((3, 3))))
    m, c, Jc = mass_properties_from_rigid_mass(M6)
    assert p1.mass == pytest.approx(m, rel=1e-13)
    assert np.allclose(p1.com, c, rtol=0, atol=1e-13)
    assert np.allclose(p1.inertia, Jc, rtol=0, atol=1e-12 * np.abs(Jc).max())
    # a heavier plate vibrates lower
    assert p1.fixed_interface_hz[0] < p0.fixed_interface_hz[0]


def test_reduced_rigid_mass_is_the_fe_rigid_mass_on_thin_plates():
    """The constraint modes reproduce rigid motions exactly, so the reduced model's rigid mass
    about an interface (G^T M_CC G) equals the FE model's (mass, com, inertia from G^T M G) to
    rounding even on thin plates, where the sparse solve alone left 3e-6 (paper-chain4's 12 mm
    panel, two interfaces)."""
    from sadacs.modes import component_effective_mass
    for name in ("paper-chain4", "hub-plate", "paper-tree-slew"):
        sc = load_scenario(f"comparisons/scenarios/{name}.toml", variant="ci")
        for rc in build_system(sc).comps:
            for i in range(len(rc.interface_names)):
                assert component_effective_mass(rc, i).rigid_check < 1e-12, (name, rc.name, i)


def test_six_dof_patch_fit_is_exact_on_rigid_motions_even_for_collinear_nodes():
    from sadacs.components import fit_operator6, rigid_modes, transport
    rng = np.random.default_rng(3)
    for pts in (np.array([[0.0, 0, 0], [0.02, 0, 0], [0.04, 0, 0]]), rng.standard_normal((5, 3)),
                np.array([[1.0, 2.0, 3.0]])):
        at = np.array([0.3, -0.1, 0.2])
        F = fit_operator6(pts, at)
        G = rigid_modes(pts, 6)                      # rigid motions [u0, theta] at the origin
        assert np.allclose(F @ G, transport(at), atol=1e-12)
    one = fit_operator6(np.array([[1.0, 2.0, 3.0]]), [1.0, 2.0, 3.0])
    assert np.allclose(one, np.eye(6), atol=1e-14)


def test_six_dof_spider_over_collinear_beam_nodes_clamps_them_together(beam100):
    """interfaces.root = { point, radius } over the first two nodes of the frame strip: an RBE2 on
    6-DOF nodes holds both, so the fixed-interface frequencies are the beam's clamped at nodes 1
    and 2 (to 1e-9); a tip sensor over the last two nodes and a lumped mass there are accepted."""
    folder, nodes, M, K = beam100
    extra = f'masses = [{{ point = [{L}, 0.0, 0.0], mass = 0.3, radius = 0.025 }}]\n'
    path = beam_scenario(folder, len(nodes), modes=6, interface="{ point = [0.0, 0.0, 0.0], radius = 0.025 }",
                         extra=extra)
    text = path.read_text().replace(f"sensors.tip = {{ node = {len(nodes)} }}",
                                    f"sensors.tip = {{ point = [{L}, 0.0, 0.0], radius = 0.025 }}")
    path.write_text(text)
    rc = build_system(load_scenario(path), cache_dir=False).comps[0]
    assert rc.mass == pytest.approx(RHO * A * L + 0.3, rel=1e-13)
    ref = clamped_hz(M + sp.csr_matrix(_tip_mass_matrix(nodes, 0.3)), K, np.arange(12), 6)
    assert np.allclose(rc.fixed_interface_hz, ref, rtol=1e-9)


def _tip_mass_matrix(nodes, m):
    """The lumped mass of the test above in the FE DOF: a point mass at the tip carried by the
    6-DOF fit of the last two nodes (so the reference model gets exactly what sadacs adds)."""
    from sadacs.components import fit_operator6, rigid_mass_matrix
    n = len(nodes)
    F = fit_operator6(nodes[[n - 2, n - 1]], nodes[n - 1])
    Mp = rigid_mass_matrix(m, np.zeros(3), np.zeros((3, 3)))
    out = np.zeros((6 * n, 6 * n))
    d = np.r_[6 * (n - 2):6 * n]
    out[np.ix_(d, d)] = F.T @ Mp @ F
    return out


def test_matrices_written_with_nine_digits_are_accepted(tmp_path):
    """Text matrices of limited precision (9 significant digits, as many exporters write them) are a
    free-free model to that precision: accepted (a null-space test on eigenvalues would call this
    100-element frame grounded: its rotational DOF are ~1e12 (rad/s)^2 stiff, so 1e-9 of rounding
    gives the rigid motions a stiffness of the order of its first mode's). The data's rounding
    moves the first clamped frequency by 1.6e-5 (measured): the precision of the file, not ours."""
    nodes, M, K = frame_beam(100)
    for label, A in (("M", M), ("K", K)):
        scipy.io.mmwrite(tmp_path / f"beam_{label}.mtx", sp.coo_matrix(A), symmetry="symmetric", precision=9)
    with open(tmp_path / "beam_nodes.csv", "w") as f:
        f.write("id,x,y,z\n")
        for i, x in enumerate(nodes):
            f.write(f"{i + 1},{x[0]:.9g},{x[1]:.9g},{x[2]:.9g}\n")
    rc = build_system(load_scenario(beam_scenario(tmp_path, len(nodes), modes=3)), cache_dir=False).comps[0]
    f1 = bending_hz(BETA_L[0], IY)
    assert rc.fixed_interface_hz[0] == pytest.approx(f1, rel=1e-4)


def test_compare_refuses_a_six_dof_model_before_any_run(tmp_path, monkeypatch, capsys):
    """The Exudyn reference floats solid models only (3 DOF per node): ``sadacs compare`` on a
    6-DOF frame model exits 2 with the reason before the rigid baseline or the fast solver runs
    (it ran both first)."""
    import comparisons.compare as cmp
    from comparisons.cli import main

    nodes, M, K = frame_beam(10)
    write_model(tmp_path, nodes, sp.csr_matrix(M), sp.csr_matrix(K))
    path = beam_scenario(tmp_path, len(nodes), modes=2)
    ran = []
    monkeypatch.setattr(cmp, "rigid_response", lambda *a, **k: ran.append(1) or (_ for _ in ()).throw(AssertionError))
    assert main(["compare", str(path), "--out", str(tmp_path / "cmp"), "-q"]) == 2
    assert "6 DOF per node" in capsys.readouterr().err and not ran
