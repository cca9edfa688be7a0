"""The Exudyn reference on components from users' files: the same FE model floats in Exudyn.

A hub-plate scene whose plate is given as Matrix Market files (written here from our hex27
assembly, 3 DOF per node) with a lumped tip mass: Exudyn's linearisation of its FFRF scene
(Exudyn's own HCB modes of the imported M, K, lumped mass included) equals sadacs' system modes;
the reference runs the scene through the command line; models it cannot float are refused with
the reason.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("exudyn")

from sadacs.merge import merge  # noqa: E402
from sadacs.modes import system_modes  # noqa: E402
from sadacs.scenario import load_scenario  # noqa: E402
from sadacs.system import build_system, fe_component  # noqa: E402

from reference.exudyn_model import linearized_frequencies  # noqa: E402
from tests.test_imported import frame_beam, plate_matrices_toml, write_model  # noqa: E402

HUB_PLATE = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "hub-plate.toml"


def _scene(folder: Path, plate: str) -> Path:
    text = HUB_PLATE.read_text()
    i = text.index("[components.plate]")
    j = text.index("[components.bus]")
    path = folder / "scene.toml"
    text = text[:i] + plate + "\n" + text[j:]
    # the ci variant without its mesh override (the files hold the ci mesh)
    text = text.replace('"components.plate.divisions=[10,1,1]", ', "")
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def matrices_scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("imported")
    comp = fe_component("plate", load_scenario(HUB_PLATE, variant="ci"))
    write_model(folder, comp.nodes, comp.M, comp.K, tag="plate")
    plate = plate_matrices_toml(8, 'masses = [{ point = [2.0, 0.0, 0.0], mass = 1.5, inertia = [[1e-3, 0, 0], '
                                   '[0, 2e-3, 0], [0, 0, 2e-3]], radius = 0.12 }]\n')
    return _scene(folder, plate)


def test_exudyn_linearisation_of_an_imported_plate_with_a_lumped_mass(matrices_scene):
    sc = load_scenario(matrices_scene, variant="ci")
    system = build_system(sc)
    plate = system.comps[sc.body_index("panel")]
    assert plate.mass == pytest.approx(2 * 0.2 * 0.02 * 2700 + 1.5, rel=1e-12)
    sm = system_modes(merge(system, None, springs=True), system)
    lm = linearized_frequencies(system)
    n = 8
    rel = np.abs(lm.flexible_hz[:n] / sm.hz[:n] - 1.0)
    assert rel.max() < 1e-6, (lm.flexible_hz[:n], sm.hz[:n])


def test_reference_command_runs_an_imported_scene(matrices_scene, tmp_path):
    from comparisons.cli import main
    out = tmp_path / "ref.csv"
    rc = main(["reference", str(matrices_scene), "--variant", "ci", "--set", "solver.duration=0.05",
               "--set", "reference.step=0.0025", "-o", str(out)])
    assert rc == 0
    df = pd.read_csv(out)
    assert len(df) == 11 and np.isfinite(df.to_numpy()).all()
    assert "sensor.panel.tip.disp.z" in df.columns
    # the hinge moves under the bang-bang torque
    assert abs(df["hinge.shoulder.angle2"].iloc[-1]) > 1e-5


def test_reference_refuses_what_it_cannot_float(tmp_path, capsys):
    from comparisons.cli import main
    nodes, M, K = frame_beam(10)
    write_model(tmp_path, nodes, M, K)
    plate = textwrap.dedent("""\
        [components.plate]
        shape = "matrices"
        mass = "beam_M.mtx"
        stiffness = "beam_K.mtx"
        nodes = "beam_nodes.csv"
        dofs_per_node = 6
        fixed_interface_modes = 4
        interfaces.root = { node = 1 }
        sensors.tip = { node = 11 }
        sensors.mid = { node = 6 }
        """)
    path = _scene(tmp_path, plate)
    rc = main(["reference", str(path), "--variant", "ci", "-o", str(tmp_path / "r.csv")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "6 DOF per node" in err and "components.plate" in err
    # the fast solver runs it
    assert main(["simulate", str(path), "--variant", "ci", "--set", "solver.duration=0.05",
                 "-o", str(tmp_path / "s.csv")]) == 0


def test_exudyn_linearisation_of_a_tetrahedral_mesh_plate(tmp_path):
    """The plate as a gmsh file of 4-node tetrahedra (quadratic tet10 elements assembled by
    scikit-fem), its root a physical surface group: Exudyn's FFRF scene of it has sadacs'
    system modes."""
    meshio = pytest.importorskip("meshio")
    skfem = pytest.importorskip("skfem")
    axes = [np.linspace(0.0, 2.0, 11), np.linspace(-0.1, 0.1, 2), np.linspace(-0.01, 0.01, 2)]
    m = skfem.MeshTet.init_tensor(*axes)
    points, cells = m.p.T.copy(), m.t.T.copy()
    a, b, c, d = (points[cells[:, i]] for i in range(4))
    left = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) < 0.0
    cells[left] = cells[left][:, [0, 2, 1, 3]]
    mesh = skfem.MeshTet1(points.T, cells.T)
    bf = mesh.facets[:, mesh.boundary_facets()]
    root_faces = bf[:, np.all(points[bf, 0] == 0.0, axis=0)].T
    mio = meshio.Mesh(points, [("triangle", root_faces), ("tetra", cells)],
                      cell_data={"gmsh:physical": [np.full(len(root_faces), 1), np.full(len(cells), 2)],
                                 "gmsh:geometrical": [np.full(len(root_faces), 1), np.full(len(cells), 1)]},
                      field_data={"root": np.array([1, 2]), "plate": np.array([2, 3])})
    meshio.write(tmp_path / "plate.msh", mio, file_format="gmsh22", binary=False)
    plate = textwrap.dedent("""\
        [components.plate]
        shape = "mesh"
        file = "plate.msh"
        material = "aluminium"
        fixed_interface_modes = 8
        interfaces.root = { group = "root" }
        sensors.tip = { point = [2.0, 0.0, 0.0] }
        sensors.mid = { point = [1.0, 0.0, 0.0] }
        """)
    sc = load_scenario(_scene(tmp_path, plate), variant="ci")
    system = build_system(sc)
    p = system.comps[sc.body_index("panel")]
    assert p.mass == pytest.approx(2 * 0.2 * 0.02 * 2700, rel=1e-12)
    assert np.allclose(p.interface_points[0], [0.0, 0.0, 0.0], atol=1e-12)
    sm = system_modes(merge(system, None, springs=True), system)
    lm = linearized_frequencies(system)
    rel = np.abs(lm.flexible_hz[:8] / sm.hz[:8] - 1.0)
    assert rel.max() < 1e-6, (lm.flexible_hz[:8], sm.hz[:8])
