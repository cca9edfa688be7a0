"""Is a run alive? Checks that make a diverged or truncated run a failure, not a data point.

A comparison is only as good as its truth: a reference that blew up still produces finite
numbers for a while, and a speedup computed from it is meaningless. ``check_run`` looks at one
output table (fast solver or reference) and returns the causes that make it unusable, each a
sentence naming the time, the channel and the physical reason:

* **stopped early / wrong grid**: the table must cover ``[0, solver.duration]`` at
  ``solver.step``;
* **non-finite values**;
* **elastic deflection beyond the linear model**: a sensor's elastic displacement
  (``sensor.<b>.<s>.disp``) larger than ``DEFLECTION_LIMIT`` times its component's size. Both
  codes model the structure by linear elasticity in a floating frame (constant stiffness, small
  strain); a deflection of 10 % of the body means the run left that model, usually because it
  diverged (a sampled loop gone unstable, a load far beyond the structure's strength);
* **flexible rotation beyond small rotations**: the flexible part of an angle channel (the run
  minus the rigid-only response) larger than ``FLEX_ROTATION_LIMIT`` rad. The method adds
  flexible rotations as vectors (paper, "Multibody Structural Merge"); the reference's flexible
  bodies are linear in their modal coordinates. Beyond 0.2 rad neither means anything.

The component size is ``ReducedComponent.size`` (twice the largest distance of an interface or
sensor point from the component's centre of mass, at least its radius of gyration), and the
deflection limit the fast solver's own run-time monitor (``sadacs.simulate.DEFLECTION_LIMIT``).
"""
from __future__ import annotations

import numpy as np

from sadacs.plant import parse_channel
from sadacs.simulate import DEFLECTION_LIMIT

from .metrics import channel_of, quantity

FLEX_ROTATION_LIMIT = 0.2


def _divergence_causes(sc) -> str:
    """What can take a run of ``sc`` that far, among what the scene has: a sampled loop (its
    control period against the retained modes), a spin (a constant-stiffness floating frame has no
    geometric stiffening: past its first clamped frequency the centrifugal softening wins and the
    deflection grows without bound), or loads beyond small deflections."""
    from sadacs.scene import sampled_loops, scene_spin
    why = []
    if sampled_loops(sc):
        why.append("a sampled loop gone unstable (see the control period solver.step and the retained modes)")
    if scene_spin(sc) > 0:
        why.append("a spin past the body's first clamped frequency, where a constant-stiffness floating frame "
                   "without geometric stiffening diverges (the Kane-Ryan-Banerjee beam above 3.80 rad/s)")
    if not why:
        return "the run diverged or the loads are beyond small deflections"
    return "the run diverged: " + "; or ".join(why) + "; or the loads are beyond small deflections"


def check_run(df, sc, system=None, rigid_df=None, label: str = "run", partial: bool = False) -> list[str]:
    """Causes (sentences) that make the output table ``df`` of a run of ``sc`` unusable; empty
    when it is alive. ``system`` (sadacs.system.System) gives component sizes for the
    deflection check; ``rigid_df`` (the rigid-only response) enables the flexible-rotation one.
    ``partial``: the table of a run that stopped (checked for what it did before it stopped)."""
    causes = []
    T, h = sc.solver.duration, sc.solver.step
    t = df["t"].to_numpy()
    n_expected = int(round(T / h)) + 1
    if partial:
        n_expected = len(t)
    elif len(t) == 0 or t[-1] < T - 0.5 * h:
        end = t[-1] if len(t) else 0.0
        causes.append(f"{label} stopped early: its table ends at t = {end:.6g} s, the run lasts {T:g} s")
        return causes
    if len(t) != n_expected or abs(t[0]) > 1e-9 * h:
        causes.append(f"{label}: its table has {len(t)} samples from t = {t[0]:.6g} s, expected "
                      f"{n_expected} from 0 at solver.step = {h:g} s")
    cols = [c for c in df.columns if c != "t"]
    X = df[cols].to_numpy()
    bad = ~np.isfinite(X)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        causes.append(f"{label}: non-finite value in {cols[j]} at t = {t[i]:.6g} s (the run diverged)")
        return causes
    if system is not None:
        for ch in sorted({channel_of(c) for c in cols if ".disp." in c}):
            b = system.body_index(parse_channel(ch).owner)
            comp = system.comps[b]
            if comp.rigid:
                continue
            D = df[[f"{ch}.{k}" for k in "xyz"]].to_numpy()
            mag = np.linalg.norm(D, axis=1)
            L = float(comp.size)
            i = int(np.argmax(mag))
            if mag[i] > DEFLECTION_LIMIT * L:
                first = int(np.argmax(mag > DEFLECTION_LIMIT * L))
                causes.append(
                    f"{label}: {ch} reaches {mag[i]:.3g} m at t = {t[i]:.4g} s (above "
                    f"{DEFLECTION_LIMIT:g} x the {L:.3g} m size of component '{comp.name}' from "
                    f"t = {t[first]:.4g} s): far outside the linear elastic model; "
                    + _divergence_causes(sc))
    if rigid_df is not None:
        tr = rigid_df["t"].to_numpy()
        both = [c for c in cols if c in rigid_df.columns]
        # a sensor's flexible rotation: the angle of the relative rotation R_rigid^T R_run (a
        # difference of rotation vectors is no rotation where a body turns past half a turn)
        for ch in sorted({channel_of(c) for c in both if ".rot." in c}):
            J = [f"{ch}.{k}" for k in "xyz"]
            if not all(k in both for k in J):
                continue
            rig = np.column_stack([np.interp(t, tr, rigid_df[k].to_numpy()) for k in J])
            ang = _relative_angle(_rotvec_to_matrix(rig), _rotvec_to_matrix(df[J].to_numpy()))
            i = int(np.argmax(ang)) if len(ang) else 0
            if len(ang) and ang[i] > FLEX_ROTATION_LIMIT:
                causes.append(f"{label}: the flexible rotation of {ch} (relative to the rigid-only "
                              f"response) reaches {ang[i]:.3g} rad at t = {t[i]:.4g} s, beyond "
                              f"{FLEX_ROTATION_LIMIT:g} rad: not a small flexible rotation; the run "
                              f"diverged or left the small-motion model")
        for c in both:
            if quantity(c) != "angle" or ".rigid" in c or ".attitude." in c or ".rot." in c:
                continue
            f = df[c].to_numpy() - np.interp(t, tr, rigid_df[c].to_numpy())
            if not len(f):
                continue
            i = int(np.argmax(np.abs(f)))
            if abs(f[i]) > FLEX_ROTATION_LIMIT:
                causes.append(f"{label}: the flexible part of {c} (the run minus the rigid-only "
                              f"response) reaches {f[i]:.3g} rad at t = {t[i]:.4g} s, beyond "
                              f"{FLEX_ROTATION_LIMIT:g} rad: not a small flexible rotation; the run "
                              f"diverged or left the small-motion model")
    return causes


def _rotvec_to_matrix(P: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices of rotation vectors (n, 3) (Rodrigues)."""
    th = np.linalg.norm(P, axis=1)
    small = th < 1e-8
    s = np.where(small, 1.0 - th ** 2 / 6, np.sin(th) / np.where(small, 1.0, th))
    c = np.where(small, 0.5 - th ** 2 / 24, (1 - np.cos(th)) / np.where(small, 1.0, th) ** 2)
    K = np.zeros((len(P), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -P[:, 2], P[:, 1], -P[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = P[:, 2], -P[:, 1], P[:, 0]
    return np.eye(3) + s[:, None, None] * K + c[:, None, None] * (K @ K)


def _relative_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle (n,) of Ra^T Rb."""
    tr = np.einsum("nij,nij->n", Ra, Rb)
    return np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
