"""Import a structure given as Matrix Market matrices and look at its modes.

A structures team delivers an FE model as assembled, free-free mass and stiffness matrices and a
node table. Here the "delivery" is a 1.5 m aluminium boom modelled with 3D Euler-Bernoulli frame
elements (6 DOF per node), written to OUT/ as boom_M.mtx, boom_K.mtx and boom_nodes.csv; the
script then attaches it to a rigid bus through a one-axis gimbal, adds a 2 kg tip mass, and
prints what a structural dynamicist checks first: the cantilever (fixed-interface) frequencies
with their effective masses, and the system modes of the assembled spacecraft.

    python examples/import_matrix_market.py [OUT]
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import scipy.io
import scipy.sparse as sp

import sadacs

E, NU, RHO = 70e9, 0.33, 2700.0
R_OUT, R_IN = 0.02, 0.018            # tube radii, m
A = np.pi * (R_OUT**2 - R_IN**2)
I = np.pi / 4 * (R_OUT**4 - R_IN**4)
J = 2 * I


def frame_matrices(length: float, n_el: int):
    """Nodes and M, K of a straight tube along x: axial and torsion linear, bending cubic."""
    h, n = length / n_el, n_el + 1
    G = E / (2 * (1 + NU))
    ke, me = np.zeros((12, 12)), np.zeros((12, 12))
    bar, bar_m = np.array([[1, -1], [-1, 1]]), np.array([[2, 1], [1, 2]]) / 6
    for d, (k, m) in {0: (E * A / h, RHO * A * h), 3: (G * J / h, RHO * J * h)}.items():
        ke[np.ix_([d, d + 6], [d, d + 6])] += k * bar
        me[np.ix_([d, d + 6], [d, d + 6])] += m * bar_m
    kb = np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                   [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]) * E * I / h**3
    mb = np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                   [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]]) * RHO * A * h / 420
    flip = np.diag([1, -1, 1, -1])          # x-z plane: ry = -duz/dx
    for dofs, f in (([1, 5, 7, 11], np.eye(4)), ([2, 4, 8, 10], flip)):
        ke[np.ix_(dofs, dofs)] += f @ kb @ f
        me[np.ix_(dofs, dofs)] += f @ mb @ f
    K, M = sp.lil_matrix((6 * n, 6 * n)), sp.lil_matrix((6 * n, 6 * n))
    for e in range(n_el):
        dofs = np.arange(6 * e, 6 * e + 12)
        K[np.ix_(dofs, dofs)] = K[np.ix_(dofs, dofs)].toarray() + ke
        M[np.ix_(dofs, dofs)] = M[np.ix_(dofs, dofs)].toarray() + me
    nodes = np.column_stack([np.linspace(0, length, n), np.zeros(n), np.zeros(n)])
    return nodes, M.tocsr(), K.tocsr()


def deliver(folder: Path, n_el: int = 30) -> int:
    nodes, M, K = frame_matrices(1.5, n_el)
    scipy.io.mmwrite(folder / "boom_M.mtx", M.tocoo(), symmetry="symmetric", precision=17)
    scipy.io.mmwrite(folder / "boom_K.mtx", K.tocoo(), symmetry="symmetric", precision=17)
    with open(folder / "boom_nodes.csv", "w") as f:
        f.write("id,x,y,z\n")
        for i, x in enumerate(nodes):
            f.write(f"{100 + i},{x[0]:.17g},{x[1]:.17g},{x[2]:.17g}\n")
    return 100 + n_el                        # the tip node's id


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tip = deliver(out)
    sc = sadacs.from_dict({
        "name": "bus-boom",
        "components": {
            "bus": {"shape": "rigid", "mass": 150.0, "inertia": [[20, 0, 0], [0, 25, 0], [0, 0, 30]],
                    "interfaces": {"port": {"point": [0.5, 0.0, 0.0]}},
                    "sensors": {"center": {"point": [0.0, 0.0, 0.0]}}},
            "boom": {"shape": "matrices", "mass": "boom_M.mtx", "stiffness": "boom_K.mtx",
                     "nodes": "boom_nodes.csv", "dofs_per_node": 6, "fixed_interface_modes": 12,
                     "interfaces": {"root": {"node": 100}}, "sensors": {"tip": {"node": tip}},
                     "masses": [{"point": [1.5, 0.0, 0.0], "mass": 2.0, "node": tip}]},
        },
        "bodies": [{"name": "bus", "component": "bus"}, {"name": "boom", "component": "boom"}],
        "hinges": [{"name": "hinge", "inboard": "bus.port", "outboard": "boom.root", "sequence": "123",
                    "free": [False, False, True]}],
        "solver": {"cutoff_hz": 50.0},
    }, base_dir=out)
    report = sadacs.mode_report(sc)
    boom = report.components["boom"]
    em = report.effective_mass["boom"]
    print(f"boom: {boom.n_nodes} nodes, mass {boom.mass:.4f} kg (tube {RHO * A * 1.5:.4f} kg + 2 kg tip)")
    print("cantilever modes (Hz) and effective mass in y, z (kg):")
    for k in range(6):
        print(f"  {em.hz[k]:9.3f}   {em.effective[k, 1]:8.4f}   {em.effective[k, 2]:8.4f}")
    print(f"kept fraction of the boom's mass: y {em.fraction[1]:.4f}, z {em.fraction[2]:.4f}")
    print("system modes:")
    print(report.table().head(6).to_string(index=False))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="sadacs-example-")))
