"""Structures from users' own finite-element models: the common form every reader returns.

A reader (Matrix Market files here, NASTRAN in :mod:`sadacs.nastran`, solid meshes in
:mod:`sadacs.mesh_import`) turns a file set into an :class:`ImportedFE`: nodes, their user ids,
assembled M and K in node-major DOF order and what the reader knows of the mesh's topology and
named node sets. :func:`sadacs.components.imported_component` then checks the matrices (symmetry,
M positive definite, the rigid null space of K) and attaches interfaces, sensors and lumped
masses exactly as for a box mesh.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class ImportedFE:
    """An assembled FE model in the component frame (SI units).

    node_ids : (n,) int, the user's node ids, in DOF order.
    nodes : (n, 3) m.
    M, K : (d n, d n) csr; DOF ``d*i + j`` is component j of node i: ux uy uz (d = 3) or
        ux uy uz rx ry rz (d = 6, rotations in rad).
    dofs_per_node : d, 3 or 6.
    neighbours : (n, n) sparse, nonzero where two nodes share an element, or None (then the
        sparsity of K stands for it: nodes coupled by K share an element).
    groups : named node sets (row indices into ``nodes``), e.g. a mesh's physical groups.
    source : JSON-able description of the files (names and sha256), for the reduction cache.
    """
    node_ids: np.ndarray
    nodes: np.ndarray
    M: sp.csr_matrix
    K: sp.csr_matrix
    dofs_per_node: int
    neighbours: sp.spmatrix | None = None
    groups: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)


def file_digest(path: str | Path) -> str:
    """sha256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_matrix(path: str | Path, where: str, square: bool = True) -> sp.csr_matrix:
    """A Matrix Market file (coordinate or array; ``symmetric`` storage expanded) as csr; real
    entries only (a complex file is refused, not truncated)."""
    import scipy.io
    try:
        A = scipy.io.mmread(str(path))
    except Exception as e:          # noqa: BLE001 - any parse failure is the user's file
        raise ValueError(f"{where}: {path} is not a readable Matrix Market file ({e})") from None
    if np.iscomplexobj(A.data if sp.issparse(A) else A):
        raise ValueError(f"{where}: {path} holds complex entries; mass, stiffness and output matrices are real")
    A = sp.csr_matrix(A, dtype=float) if not sp.issparse(A) else A.tocsr().astype(float)
    if square and A.shape[0] != A.shape[1]:
        raise ValueError(f"{where}: {path} is {A.shape[0]} x {A.shape[1]}, not square")
    return A


def read_node_table(path: str | Path, where: str) -> tuple[np.ndarray, np.ndarray]:
    """A node table: one header line, then ``id,x,y,z`` per node (m). Returns (ids, xyz)."""
    import pandas as pd
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except Exception as e:          # noqa: BLE001
        raise ValueError(f"{where}: {path} is not a readable CSV node table ({e})") from None
    if df.shape[1] != 4 or len(df) == 0:
        raise ValueError(f"{where}: {path} must have one header line, then id,x,y,z per node "
                         f"(got {df.shape[1]} columns, {len(df)} rows)")
    ids = df.iloc[:, 0].to_numpy()
    try:
        xyz = df.iloc[:, 1:].apply(pd.to_numeric).to_numpy(dtype=float)
    except (ValueError, TypeError):
        raise ValueError(f"{where}: {path}: coordinates must be numbers (columns "
                         f"{list(df.columns[1:])})") from None
    if not np.issubdtype(ids.dtype, np.integer):
        # ids written as floats (np.savetxt writes 1.000e+00) are accepted when integral
        try:
            f = np.asarray(ids, dtype=float)
        except (TypeError, ValueError):
            f = None
        if f is None or not np.all(np.isfinite(f)) or not np.all(f == np.round(f)):
            raise ValueError(f"{where}: {path}: node ids must be integers (column {df.columns[0]!r}; "
                             f"a trailing comma on each row also shifts the columns)")
        ids = np.round(f)
    if not np.isfinite(xyz).all():
        raise ValueError(f"{where}: {path}: coordinates must be finite numbers")
    return ids.astype(np.int64), xyz


def read_matrices(spec, where: str) -> ImportedFE:
    """An :class:`ImportedFE` from a scenario ``MatricesComponent`` (Matrix Market M, K and a
    node table; sizes, symmetry and the null space are checked by
    :func:`sadacs.components.check_fe_matrices`)."""
    M = read_matrix(spec.mass, f"{where}.mass")
    K = read_matrix(spec.stiffness, f"{where}.stiffness")
    ids, xyz = read_node_table(spec.nodes, f"{where}.nodes")
    source = {"format": "matrix_market", "dofs_per_node": int(spec.dofs_per_node)}
    for k in ("mass", "stiffness", "nodes"):
        f = Path(getattr(spec, k))
        source[k] = {"file": f.name, "sha256": file_digest(f)}
    return ImportedFE(ids, xyz, M, K, int(spec.dofs_per_node), source=source)
