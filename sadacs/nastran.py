"""NASTRAN structural models: GRIDs from a BDF, M and K from an OP4 file or a DMIG punch file.

:func:`read_nastran` turns a NASTRAN file set into the common form
:class:`sadacs.fe_import.ImportedFE`. The files are read with pyNastran (the field's reader):
its BDF reader for the bulk data (GRID, coordinate systems, SET1) and for DMIG punch files, its
``read_op4`` for OUTPUT4 files. Nothing here parses those formats itself.

Conventions
-----------
* Node order is NASTRAN's g-set order: ascending GRID id. The matrices as stored carry 6 DOF per
  GRID (T1 T2 T3 R1 R2 R3, i.e. ux uy uz rx ry rz) in that order, each GRID's DOFs in its
  displacement coordinate system (GRID field CD).
* The returned M and K are in the basic coordinate system (the component frame), node-major:
  DOF ``d*i + j`` is component j of node i. Rotations are in rad.
* Units are the model's own: NASTRAN is unit-agnostic and nothing is converted. sadacs works in
  SI (m, kg, N, s), so the model must be too (then M is in kg, kg m and kg m^2 terms, K in N/m,
  N and N m/rad terms, node positions in m).
"""
from __future__ import annotations

import io
import math
import re
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .fe_import import ImportedFE, file_digest

__all__ = ["read_nastran", "PYNASTRAN_INSTALL"]

#: How pyNastran is installed next to sadacs. pyNastran 1.4.1's metadata pins numpy<2, which
#: would break the rest of the environment, so it goes in without its dependencies (the two it
#: really needs at run time are named).
PYNASTRAN_INSTALL = "pip install --no-deps pyNastran==1.4.1 cpylog docopt-ng"

# Bulk-data cards read from the BDF. Restricting pyNastran to these keeps a user's full deck
# (elements, properties, loads, cards pyNastran may not know) from stopping the import.
_BDF_CARDS = ["GRID", "GRDSET", "SPOINT", "EPOINT",
              "CORD1R", "CORD1C", "CORD1S", "CORD2R", "CORD2C", "CORD2S", "CORD3G",
              "SET1"]

# Relative asymmetry (max |A - A^T| / max |A|) above which M or K is refused.
_SYMMETRY_RTOL = 1e-8

# How many ids a refusal lists before it only gives the count.
_SHOW = 10


def _in1d(ar1, ar2, assume_unique=False, invert=False, *, kind=None):
    """numpy's former ``in1d``: ``isin`` on the raveled first argument (a 1-D boolean array)."""
    return np.isin(np.ravel(ar1), ar2, assume_unique=assume_unique, invert=invert, kind=kind)


def _pynastran():
    """Import pyNastran's readers (lazily: importing sadacs does not import pyNastran).

    Returns ``(read_bdf, read_op4)``.
    """
    # pyNastran 1.4.1 binds ``np.in1d`` at import time (pyNastran.bdf.bdf: ``in1d = np.in1d``),
    # and numpy 2.4 removed ``in1d`` (deprecated since 2.0 in favour of ``isin``). Install the
    # documented equivalent (``isin`` of the raveled first argument) only where numpy lacks it,
    # so a numpy that still has ``in1d`` is left untouched.
    if not hasattr(np, "in1d"):
        np.in1d = _in1d
    try:
        import pyNastran  # noqa: F401  (first, so a missing package is reported as such)
        from pyNastran.bdf.bdf import read_bdf
        from pyNastran.op4.op4 import read_op4
    except ImportError as exc:
        raise ImportError(
            "reading NASTRAN models needs pyNastran 1.4.1, installed without its dependencies "
            f"(its metadata pins numpy<2): {PYNASTRAN_INSTALL}") from exc
    return read_bdf, read_op4


def _ids(ids) -> str:
    """A short, readable list of ids for an error message."""
    ids = [int(i) for i in ids]
    text = ", ".join(str(i) for i in ids[:_SHOW])
    return f"{text}, ... ({len(ids)} in all)" if len(ids) > _SHOW else text


# ----------------------------------------------------------------------------- the BDF: grids

def _read_model(read_bdf, bdf: Path):
    """The BDF's GRIDs, coordinate systems and SET1s; GRIDs and systems cross-referenced."""
    from pyNastran.bdf.errors import MissingDeckSections
    try:
        model = read_bdf(str(bdf), xref=False, read_cards=_BDF_CARDS, debug=None)
    except MissingDeckSections:
        text = bdf.read_text(errors="replace")
        if not re.search(r"^\s*BEGIN\s+BULK", text, re.IGNORECASE | re.MULTILINE):
            # Bulk data alone (no executive or case control, no BEGIN BULK): read it as such.
            model = read_bdf(str(bdf), punch=True, xref=False, read_cards=_BDF_CARDS, debug=None)
        elif re.search(r"^\s*INCLUDE", text, re.IGNORECASE | re.MULTILINE):
            raise ValueError(f"{bdf.name} has BEGIN BULK but no executive and case control (no CEND before "
                             f"it) and INCLUDEs other files: add the control sections (at least a CEND line "
                             f"before BEGIN BULK) or remove the BEGIN BULK line") from None
        else:
            # BEGIN BULK without the sections before it (pyNastran reads it neither as a deck nor as
            # bulk data: "Is there a second BEGIN BULK in your deck?"): an empty case control
            model = read_bdf(io.StringIO("CEND\n" + text), xref=False, read_cards=_BDF_CARDS, debug=None)
    points = sorted(model.spoints) + sorted(model.epoints)
    if points:
        raise ValueError(
            f"{bdf.name} defines scalar or extra points (SPOINT/EPOINT {_ids(points)}); only "
            "GRID points can be imported (the component form has 3 or 6 DOF per node)")
    if model.superelement_models:
        raise ValueError(f"{bdf.name} has part superelements (BEGIN SUPER); give the residual "
                         "structure's model alone")
    grdset = model.grdset
    if grdset is not None and (grdset.cp or grdset.cd):
        # pyNastran stores a blank GRID CP/CD field as 0, so GRDSET's defaults cannot be told
        # from an explicit basic system: refuse rather than guess.
        raise ValueError(
            f"{bdf.name} has a GRDSET with CP={grdset.cp}, CD={grdset.cd}; write CP and CD "
            "on the GRID cards instead (a blank GRID field and an explicit 0 cannot be told "
            "apart once read)")
    if not model.nodes:
        raise ValueError(f"{bdf.name} has no GRID cards")
    model.cross_reference(
        xref=True, xref_nodes=True, xref_elements=False, xref_nodes_with_elements=False,
        xref_properties=False, xref_masses=False, xref_materials=False, xref_loads=False,
        xref_constraints=False, xref_aero=False, xref_sets=False, xref_optimization=False)
    return model


def _displacement_frame(coord, xyz_basic: np.ndarray) -> np.ndarray:
    """(3, 3) matrix L with ``u_cd = L @ u_basic`` for a GRID at ``xyz_basic`` with CD = ``coord``.

    The rows of L are the displacement directions (T1, T2, T3; also R1, R2, R3) in basic.
    pyNastran's ``beta()`` gives the rows i, j, k of the system's rectangular axes in basic
    (``p_basic = p_local @ beta + origin``). A cylindrical system's directions are (r, theta, z)
    and a spherical one's (R, theta, phi), which turn with the grid's position in the system.
    """
    beta = coord.beta()
    kind = getattr(coord, "Type", None)
    if kind == "R":
        return beta
    local = coord.transform_node_to_local(xyz_basic)  # (r, theta deg, z) or (R, theta deg, phi deg)
    if kind == "C":
        c, s = math.cos(math.radians(local[1])), math.sin(math.radians(local[1]))
        turn = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    elif kind == "S":
        th, ph = math.radians(local[1]), math.radians(local[2])
        ct, st, cp, sp_ = math.cos(th), math.sin(th), math.cos(ph), math.sin(ph)
        turn = np.array([[st * cp, st * sp_, ct],
                         [ct * cp, ct * sp_, -st],
                         [-sp_, cp, 0.0]])
    else:
        raise ValueError(f"coordinate system {coord.cid} ({coord.type}) used as a GRID's CD is "
                         "not rectangular, cylindrical or spherical")
    return turn @ beta


def _grids(model):
    """GRID ids (ascending), basic positions (n, 3) and per-grid frames (n, 3, 3) or None.

    ``frames[i]`` maps basic to grid i's displacement system; None when every CD is basic.
    """
    ids = np.array(sorted(model.nodes), dtype=np.int64)
    nodes = np.empty((len(ids), 3))
    frames = np.tile(np.eye(3), (len(ids), 1, 1))
    rotated = False
    for i, nid in enumerate(ids):
        grid = model.nodes[int(nid)]
        nodes[i] = grid.get_position()
        if grid.cd == -1:
            raise ValueError(f"GRID {nid} is a fluid grid (CD=-1); only structural GRIDs "
                             "can be imported")
        if grid.cd != 0:
            frames[i] = _displacement_frame(grid.cd_ref, nodes[i])
            rotated = True
    return ids, nodes, (frames if rotated else None)


def _set1_groups(model, ids: np.ndarray) -> dict:
    """SET1 cards listing GRID ids only, as groups "set<id>" of row indices into ``nodes``."""
    row = {int(nid): i for i, nid in enumerate(ids)}
    groups = {}
    for sid, card in sorted(model.sets.items()):
        members = [int(g) for g in getattr(card, "ids", [])]
        if members and all(g in row for g in members):
            groups[f"set{sid}"] = np.array(sorted({row[g] for g in members}), dtype=np.int64)
    return groups


# ----------------------------------------------------------------------------- the matrices

def _check_square(A, label: str, n_grids: int) -> None:
    rows, cols = A.shape
    if rows != cols:
        raise ValueError(f"{label} is {rows} x {cols}: not square")
    if rows != 6 * n_grids:
        raise ValueError(
            f"{label} has {rows} rows, but the BDF's {n_grids} GRIDs make a g-set of "
            f"6 x {n_grids} = {6 * n_grids} DOFs (6 per GRID, ascending id)")


def _check_symmetric(A: sp.csr_matrix, label: str) -> None:
    scale = abs(A).max() if A.nnz else 0.0
    gap = abs(A - A.T).max() if A.nnz else 0.0
    if gap > _SYMMETRY_RTOL * scale:
        raise ValueError(f"{label} is not symmetric: max |A - A^T| = {gap:.3g} against "
                         f"max |A| = {scale:.3g}")


def _op4_matrices(read_op4, path: Path, names: list[str], n_grids: int) -> list[sp.csr_matrix]:
    """The named matrices of an OUTPUT4 file (ascii or binary), as (6n, 6n) csr in g-set order."""
    found = read_op4(str(path), matrix_names=list(names), debug=False)
    missing = [name for name in names if name not in found]
    if missing:
        present = sorted(read_op4(str(path), debug=False))  # the error path: list every name
        raise ValueError(f"{path.name} has no matrix {', '.join(missing)}; it holds: "
                         f"{', '.join(present) or 'none'}")
    out = []
    for name in names:
        data = found[name].data
        if isinstance(data, list):
            raise ValueError(f"{path.name} holds {len(data)} matrices named {name}")
        if np.iscomplexobj(data):
            raise ValueError(f"{name} in {path.name} is complex; M and K must be real")
        A = sp.csr_matrix(data, dtype=np.float64)
        label = f"{name} in {path.name}"
        _check_square(A, label, n_grids)
        A.eliminate_zeros()
        _check_symmetric(A, label)
        out.append(A)
    return out


def _dmig_matrix(dmig, label: str, ids: np.ndarray, bdf_name: str) -> sp.csr_matrix:
    """One real square (ifo=1) or symmetric (ifo=6) DMIG as (6n, 6n) csr in g-set order.

    Every entry is labelled by its column (GJ, CJ) and row (Gi, Ci) grid and component 1-6.
    A symmetric DMIG stores each off-diagonal term once, above or below the diagonal; it is
    mirrored here to the full matrix.
    """
    if dmig.tin not in (1, 2):
        raise ValueError(f"{label} is complex (TIN={dmig.tin}); M and K must be real")
    if dmig.matrix_form not in (1, 6):
        raise ValueError(f"{label} has IFO={dmig.matrix_form}; M and K must be square (IFO=1) "
                         "or symmetric (IFO=6)")
    gcj = np.asarray(dmig.GCj, dtype=np.int64).reshape(-1, 2)
    gci = np.asarray(dmig.GCi, dtype=np.int64).reshape(-1, 2)
    values = np.asarray(dmig.Real, dtype=np.float64).ravel()
    size = 6 * len(ids)

    grid_ids = np.concatenate([gcj[:, 0], gci[:, 0]])
    unknown = np.setdiff1d(grid_ids, ids)
    if unknown.size:
        raise ValueError(f"{label} has terms at points {_ids(unknown)}, which are not GRIDs of "
                         f"{bdf_name} (scalar points and undefined grids are refused)")
    comps = np.concatenate([gcj[:, 1], gci[:, 1]])
    if comps.size and (comps.min() < 1 or comps.max() > 6):
        bad = np.unique(grid_ids[(comps < 1) | (comps > 6)])
        raise ValueError(f"{label} has terms with components outside 1-6 (scalar points) at "
                         f"points {_ids(bad)}")

    cols = 6 * np.searchsorted(ids, gcj[:, 0]) + gcj[:, 1] - 1
    rows = 6 * np.searchsorted(ids, gci[:, 0]) + gci[:, 1] - 1
    if dmig.matrix_form == 6:
        # One triangle: the term (i, j) stands for (j, i) too; entering both is an error.
        key_r, key_c = np.minimum(rows, cols), np.maximum(rows, cols)
    else:
        key_r, key_c = rows, cols
    keys = key_r * size + key_c
    unique, counts = np.unique(keys, return_counts=True)
    if np.any(counts > 1):
        twice = unique[counts > 1]
        r, c = twice[0] // size, twice[0] % size
        where = (f"(grid {ids[r // 6]} component {r % 6 + 1}, grid {ids[c // 6]} "
                 f"component {c % 6 + 1})")
        what = ("above and below the diagonal" if dmig.matrix_form == 6 else "more than once")
        raise ValueError(f"{label} gives {len(twice)} terms {what}, the first at {where}")

    if dmig.matrix_form == 6:
        off = rows != cols
        rows, cols = np.concatenate([rows, cols[off]]), np.concatenate([cols, rows[off]])
        values = np.concatenate([values, values[off]])
    A = sp.csr_matrix((values, (rows, cols)), shape=(size, size))
    A.eliminate_zeros()
    if dmig.matrix_form == 1:
        _check_symmetric(A, label)
    return A


def _dmig_matrices(read_bdf, path: Path, names: list[str], ids: np.ndarray,
                   bdf_name: str) -> list[sp.csr_matrix]:
    """The named DMIG matrices of a punch file (bulk data, no executive or case control)."""
    deck = read_bdf(str(path), punch=True, xref=False, read_cards=["DMIG"], debug=None)
    missing = [name for name in names if name not in deck.dmig]
    if missing:
        raise ValueError(f"{path.name} has no DMIG {', '.join(missing)}; it holds: "
                         f"{', '.join(sorted(deck.dmig)) or 'none'}")
    return [_dmig_matrix(deck.dmig[name], f"DMIG {name} in {path.name}", ids, bdf_name)
            for name in names]


def _to_basic(frames: np.ndarray, *matrices: sp.csr_matrix) -> list[sp.csr_matrix]:
    """Matrices in the grids' displacement systems turned to basic: ``A_basic = T^T A_cd T``.

    ``T`` is block diagonal, ``u_cd = T u_basic``: per grid, its 3x3 frame once for the
    translations and once for the rotations.
    """
    n = len(frames)
    blocks = np.repeat(frames, 2, axis=0)                      # (2n, 3, 3)
    base = 3 * np.arange(2 * n)
    rows = np.repeat(base, 9) + np.tile(np.repeat(np.arange(3), 3), 2 * n)
    cols = np.repeat(base, 9) + np.tile(np.tile(np.arange(3), 3), 2 * n)
    T = sp.csr_matrix((blocks.ravel(), (rows, cols)), shape=(6 * n, 6 * n))
    T.eliminate_zeros()
    return [sp.csr_matrix(T.T @ A @ T) for A in matrices]


def _dofs_kept(M: sp.csr_matrix, K: sp.csr_matrix, ids: np.ndarray) -> int:
    """3 if no GRID's rotational DOFs carry a term of M or K, 6 if every GRID's do; else refuse."""
    coupled = abs(M) + abs(K)
    coupled = coupled + coupled.T                              # a term in the row or the column
    coupled.eliminate_zeros()
    per_dof = coupled.getnnz(axis=1).reshape(-1, 6)
    has_rotations = per_dof[:, 3:].sum(axis=1) > 0
    if has_rotations.all():
        return 6
    if not has_rotations.any():
        return 3
    raise ValueError(
        "some GRIDs carry rotational DOFs and some do not (the component form needs one DOF "
        f"count per node): with rotations: grids {_ids(ids[has_rotations])}; without: grids "
        f"{_ids(ids[~has_rotations])}")


def _keep(A: sp.csr_matrix, n: int) -> sp.csr_matrix:
    """The ux uy uz rows and columns of a 6-per-node matrix."""
    keep = (6 * np.arange(n)[:, None] + np.arange(3)).ravel()
    return sp.csr_matrix(A[keep][:, keep])


# ----------------------------------------------------------------------------- the reader

def _warn_unused_cards(model, bdf: Path) -> None:
    """A warning naming the cards of the bulk data that do not enter the model: M and K come from
    the OP4 or DMIG matrices alone, so elements, properties, materials, lumped masses (CONM2...),
    rigid elements, constraints and loads in the deck are not read (a 0.81 kg CONM2 at a beam's
    tip was dropped without a word). Matrices exported with them in (PARAM,EXTOUT) already hold
    their contribution."""
    import warnings
    read = {c.upper() for c in _BDF_CARDS} | {"PARAM", "EIGRL", "EIGR", "ENDDATA", "INCLUDE"}
    kinds = {name: n for name, n in (getattr(model, "card_count", None) or {}).items()
             if name.upper() not in read}
    if kinds:
        listed = ", ".join(f"{n} {t}" for t, n in sorted(kinds.items()))
        warnings.warn(f"{bdf.name}: the bulk data's {listed} card(s) are not read: M and K come from the "
                      f"OP4/DMIG matrices alone, with only the GRIDs (positions, CD systems) and SET1 groups of "
                      f"the deck; a mass or element the matrices do not hold is not in the model (add lumped "
                      f"masses as the component's `masses`)", RuntimeWarning, stacklevel=3)


def read_nastran(bdf: str | Path, op4: str | Path | None = None, punch: str | Path | None = None,
                 mass: str = "MGG", stiffness: str = "KGG") -> ImportedFE:
    """Read a NASTRAN structural model into :class:`sadacs.fe_import.ImportedFE`.

    Parameters
    ----------
    bdf : the bulk data (a full input deck or bulk data alone, includes followed). Its GRID
        cards give the nodes: positions in basic through their CP systems, DOFs in their CD
        systems (rectangular, cylindrical or spherical). SET1 cards listing GRIDs only become
        groups ``"set<id>"``.
    op4 : an OUTPUT4 file (ascii or binary) holding M and K in g-set order: 6 DOF per GRID
        (T1 T2 T3 R1 R2 R3), GRIDs by ascending id, each GRID's DOFs in its CD system.
    punch : a punch file of DMIG bulk-data cards (e.g. from PARAM,EXTOUT,DMIGPCH) holding M and
        K, every term labelled by (grid, component 1-6); square (IFO=1) or symmetric (IFO=6,
        each off-diagonal term given once, above or below the diagonal).
        Exactly one of ``op4`` and ``punch``.
    mass, stiffness : the matrices' names in that file (case-insensitive; default MGG, KGG).

    Returns
    -------
    ImportedFE with ``node_ids`` the GRID ids ascending, ``nodes`` (n, 3) in basic, M and K
    (csr) in basic and node-major DOF order, ``dofs_per_node`` 6 (ux uy uz rx ry rz) or 3
    (ux uy uz) when no GRID's rotational DOFs carry a term (solid-element models),
    ``neighbours`` None (K's sparsity stands for the topology), ``groups`` from SET1 and
    ``source`` naming the files with their sha256. Units are the model's (sadacs expects SI).

    Raises
    ------
    ImportError if pyNastran is not installed (the install line is in the message).
    ValueError naming the problem: both or neither of op4/punch; a matrix name absent (the
    names present are listed); a matrix not square, or its size not 6 x the number of GRIDs;
    M or K not symmetric or complex; SPOINT/EPOINT or other non-GRID points; a DMIG term given
    twice; some GRIDs with rotational DOFs and some without (both lists named).
    """
    if (op4 is None) == (punch is None):
        raise ValueError("give exactly one of op4 (an OUTPUT4 file) and punch (a DMIG punch "
                         "file) for M and K" + ("; both were given" if op4 is not None else ""))
    read_bdf, read_op4 = _pynastran()
    bdf = Path(bdf)
    names = [mass.strip().upper(), stiffness.strip().upper()]

    model = _read_model(read_bdf, bdf)
    _warn_unused_cards(model, bdf)
    ids, nodes, frames = _grids(model)
    if op4 is not None:
        matrix_file, kind = Path(op4), "op4"
        M, K = _op4_matrices(read_op4, matrix_file, names, len(ids))
    else:
        matrix_file, kind = Path(punch), "punch"
        M, K = _dmig_matrices(read_bdf, matrix_file, names, ids, bdf.name)

    if frames is not None:
        M, K = _to_basic(frames, M, K)
    dofs = _dofs_kept(M, K, ids)
    if dofs == 3:
        M, K = _keep(M, len(ids)), _keep(K, len(ids))
    M.sort_indices()
    K.sort_indices()

    source = {"format": "nastran", "bdf": bdf.name, "bdf_sha256": file_digest(bdf)}
    includes = [Path(f) for f in getattr(model, "active_filenames", [])
                if Path(f).resolve() != bdf.resolve()]
    if includes:
        source["bdf_includes"] = [{"name": f.name, "sha256": file_digest(f)} for f in includes]
    source.update({kind: matrix_file.name, f"{kind}_sha256": file_digest(matrix_file),
                   "mass": names[0], "stiffness": names[1]})
    return ImportedFE(node_ids=ids, nodes=nodes, M=M, K=K, dofs_per_node=dofs, neighbours=None,
                      groups=_set1_groups(model, ids), source=source)
