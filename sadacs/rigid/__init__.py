"""Nonlinear rigid-body tree solver (the SADACS "MBDY" role): a free-floating root body carrying a
tree of bodies joined by 1-3 axis Euler-sequence gimbals with springs and dampers.

Model
-----
:class:`RigidTree` holds :class:`RigidBody` objects (``bodies[0]`` is the free-floating root) and
one :class:`GimbalJoint` per non-root body, in topological order.  A gimbal joins the inboard body
``p`` and the outboard body ``q``; with the conventions of :mod:`sadacs.gimbal` and
:mod:`sadacs.rotations` (``R_ab`` maps b components to a components)::

    R_{N<-q} = R_{N<-p} @ p_triad @ gimbal.euler_matrix(axes, angles) @ q_triad.T
    r_q + R_{N<-q} @ q_point = r_p + R_{N<-p} @ p_point          (the joint points coincide)

``angles`` are the free Euler angles where ``free`` and ``locked_angles`` elsewhere.  The relative
angular velocity of q w.r.t. p, in the p triad, is ``Pi[:, free] @ theta_dot_free``.

Coordinates (all arrays float64)
--------------------------------
* ``q  = [r (3), quat (4), theta_free (nf)]``, ``nq = 7 + nf``: ``r`` root-origin position in N,
  ``quat = [w, x, y, z]`` the root attitude (body -> N, i.e. ``quat_to_matrix(quat) = R_{N<-root}``),
  ``theta_free`` the free Euler angles, joint by joint (joint order of ``tree.joints``) and axis
  1..3 within a joint.
* ``v  = [v_lin (3), omega (3), theta_dot_free (nf)]``, ``nv = 6 + nf``: root-origin velocity and
  root angular velocity, both in root-body components (Pinocchio free-flyer LOCAL convention,
  linear first); then the Euler-angle rates.  ``a = dv/dt`` (body-frame component derivatives).
* ``tau`` (nv): force on the root at its origin and torque about its origin, both in root-body
  components, then the gimbal torques, each the generalised force conjugate to its Euler angle
  (acting + on q and - on p).
* ``f_ext`` (nbodies, 6): ``[force (3), torque about the body origin (3)]`` on each body, in that
  body's frame.
* body twists returned by :func:`forward_kinematics`: ``[velocity of the body origin (3), angular
  velocity (3)]`` in body components.

Springs and dampers are *not* part of :func:`rnea`, :func:`nonlinear_effects` or
:func:`forward_dynamics`: the caller adds :func:`passive_torques` to ``tau``.  The integrators
(:func:`step_rk4`, :func:`integrate`) add them themselves inside every Runge-Kutta stage.

Package layout
--------------
``model`` (bodies, joints, the tree and its packed constant arrays), ``kernels`` (numba: kinematics,
ABA, RNEA, CRBA, energy/momentum, forward kinematics, the RKMK4 step), ``so3`` (allocation-free
SO(3) helpers shared with the compiled loop's channel recovery), ``api`` (the validated Python
functions below), ``batch`` (the SIMD batched ABA, imported only when used).

Implementation
--------------
:func:`compile_tree` decomposes every gimbal into a chain of single-axis revolute "links" (a
locked Euler rotation is folded into the next constant placement; the links between the axes of
one gimbal are massless; a body whose gimbal has no free axis is welded to its parent's link).
The resulting link tree is packed once into two flat arrays; numba kernels (``cache=True``) work
on those with a preallocated work array, so a call allocates only its output.

All spatial quantities are expressed in the instantaneous root-body frame, about the root origin
(a "world-frame" formulation whose world is the root).  Without gravity the accelerations in
these coordinates do not depend on the root pose, no per-link coordinate transform of an
articulated inertia is needed, and the numbers stay well scaled however far the spacecraft is from
the N origin.

Forward dynamics uses the articulated-body algorithm (ABA, O(n)) rather than CRBA + Cholesky
(O(n^2) to build, O(n^3) to factor): for the trees of interest (nv ~ 10-30, mostly one-axis
links with coordinate axes) ABA needs fewer operations, touches no n x n matrix and has no
dense factorisation apart from the 6 x 6 root block, which is what makes the per-state batched
cost small.  CRBA is provided separately (:func:`mass_matrix`) for linearisation and checks.
No gimbal-lock check is made in the kernels (a singular gimbal gives inf/nan accelerations);
:func:`check_regular` applies :func:`gimbal.check_regular` to every joint.

:func:`forward_dynamics_batch` runs a second implementation of the same ABA, laid out as
structure-of-arrays over blocks of 32 states so that LLVM vectorises it across states (with a
polynomial sincos, since libm calls do not vectorise); it matches :func:`forward_dynamics` to
round-off (tested) and spreads blocks over a few threads (GIL released).

Integrator
----------
:func:`step_rk4` is one Runge-Kutta-Munthe-Kaas step with the classical RK4 tableau.  Position,
Euler angles and velocities are ordinary RK4.  The attitude is written ``R = R0 exp(phi)`` with
``phi' = dexpinv_so3(phi, omega)``, ``phi(0) = 0``, and ``phi`` is integrated by the same tableau
(stage attitudes ``R0 exp(phi_i)``), so the attitude is 4th order and stays exactly on SO(3).
The closed forms are those of :func:`rotations.exp_so3` / :func:`rotations.dexpinv_so3`,
re-coded allocation-free for numba (tested equal).  Loads are sampled at t, t+h/2, t+h; springs
and dampers are evaluated from every stage state.  Measured (tests/test_rigid.py, 3-gimbal
spacecraft, 100 s): momentum drift 1.5e-11 relative at h = 2.5e-3 with internal torques,
energy drift 1.2e-11 relative at h = 1e-3 with springs only; fitted order 4.0 (attitude and
angles).
"""
from __future__ import annotations

from .api import (Kinematics, check_regular, energy, energy_momentum, forward_dynamics, forward_kinematics,
                  integrate, mass_matrix, momentum, nonlinear_effects, passive_torques, rnea, step_rk4)
from .kernels import _energy_momentum_core, _fk_core, _step_core  # noqa: F401  (the compiled loop)
from .kernels import forward_dynamics_kernel
from .model import GimbalJoint, PackedTree, RigidBody, RigidTree, compile_tree, make_gimbal, nq_nv
from .so3 import _dexpinv_into, _exp_so3_into, _quat_to_R  # noqa: F401  (private: tests, loop)

__all__ = [
    "RigidBody", "GimbalJoint", "RigidTree", "PackedTree", "Kinematics", "compile_tree",
    "forward_kinematics", "mass_matrix", "nonlinear_effects", "rnea", "passive_torques",
    "forward_dynamics", "forward_dynamics_batch", "energy", "momentum", "energy_momentum", "step_rk4", "integrate",
    "check_regular", "make_gimbal", "nq_nv", "forward_dynamics_kernel",
]


def __getattr__(name):
    # the batched ABA (sadacs.rigid.batch) is not on the solver's path: imported when first used
    if name in ("forward_dynamics_batch", "_sincos_block"):
        from . import batch
        return getattr(batch, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
