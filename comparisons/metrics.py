"""Error metrics between a fast-solver history and a reference (all named and documented).

Every metric compares one column ``a`` (the run measured) with the same column ``b`` of the
truth (the converged reference), on the common sample times.

**Total-motion metrics** are normalised by the truth's own excursion ``S = max_t |b(t) - b(0)|``
(so an angle that starts at a locked offset is measured by how far it moves), taken over all
components of a vector channel:

* ``nrms``     : ``RMS_t(a - b) / S`` over the whole history.
* ``peak``     : ``max_t |a - b| / S``.
* ``early``    : ``max |a - b| / max |b - b(0)|`` over the early window ``[0, T_e]`` (the paper's
  fig. 6 "triangular excursion": the first flexible response to the torque pulse).
* ``envelope`` : ``max_t |E_a - E_b| / max E_b`` with ``E`` the running maximum of ``|x - x(0)|``
  over windows of ``W`` seconds: insensitive to the phase drift of long undamped vibration.
* ``first_half``: ``max |a - b| / S`` over the first half of the run (gimbal-angle criterion).

**Flexible-part metrics.** Hinge and attitude channels are dominated by the rigid slew, so an
error normalised by ``S`` says nothing about the flexible solution. The *flexible part* of a
column is the column minus the same scene's rigid-only response ``r`` (the rigid tree alone,
same loads and controllers): ``b_f = b - r`` for the truth, ``a_f = a - r`` for the run. Both
are taken against the same ``r``, so ``a_f - b_f = a - b``: what changes is the normalisation,
by the flexible excursion ``S_f = max_t |b_f(t) - b_f(0)|`` (over the channel's components):

* ``flex_nrms`` : ``RMS_t(a - b) / S_f``; ``flex_peak`` : ``max_t |a - b| / S_f``;
* ``flex_early``: ``max |a - b| / S_f(early)`` over the early window.

A run that drops its flexible solution (``a = r``) has ``flex_nrms = RMS(b_f) / S_f``, of order
0.3-0.7: no flexible-part threshold below that passes it.

**Noise floor.** A channel whose truth excursion ``S`` (or flexible excursion ``S_f``) is below
``NOISE_FLOOR_REL`` times the scene's scale for its quantity is marked "no signal" (``signal`` /
``flex_signal`` false): it is left out of headlines, matched accuracy, gates and figures. The
scene's scale of a quantity (``angle``: hinge angles, sensor rotations, attitudes, rad;
``rate``: rad/s; ``length``: displacements and positions, m) is the largest total excursion of
the truth over the columns of that quantity; for ``length``, at least the size of the scene's
largest component (``scene_size``: a structure of 3 m has a length scale of 3 m even when its
outputs are elastic displacements of microns); for ``angle``, at least the largest elastic
displacement over that size, and for ``rate`` that angle over the duration (a scene that only
translates has no rotation to scale its rotations' rounding by). ``NOISE_FLOOR_REL = 1e-6``: about a hundred
times the reference's Newton tolerance (relative 1e-8 of the state) and the level of the
reference's known modelling lag (its ZOH torques lag by O(h): 3e-7 rad on closed-loop-slew),
far below the flexible responses that matter (1e-4..1e-2 of the scale in the library).

**Headline.** The headline of a run is its worst ``flex_nrms`` over the comparable columns that
carry flexible signal, with the column named (``headline``); a scene without any flexible signal
(a rigid scene) falls back to the worst total ``nrms``.

Hinge ``rigid<k>`` columns are the fast solver's rigid part; the reference has no rigid/flexible
split (it writes the total there), so they are not compared with it (``comparable``). ``body.*``
columns are compared on their total motion only (``flexible_part_defined``).

Values are dimensionless; ``inf`` means the truth does not move (S = 0) but the run does.
"""
from __future__ import annotations

import numpy as np

from sadacs.plant import parse_channel

METRICS = ("nrms", "peak", "early", "first_half", "envelope")
FLEX_METRICS = ("flex_nrms", "flex_peak", "flex_early")
HEADLINE_METRIC = "flex_nrms"
NOISE_FLOOR_REL = 1e-6
QUANTITIES = ("angle", "rate", "length")


def _scale(b: np.ndarray) -> float:
    return float(np.max(np.abs(b - b[0]))) if len(b) else 0.0


def _ratio(num: float, den: float) -> float:
    if den > 0:
        return num / den
    return 0.0 if num == 0 else float("inf")


def running_envelope(t: np.ndarray, x: np.ndarray, window: float) -> np.ndarray:
    """Running maximum of |x - x(0)| over the trailing ``window`` seconds."""
    y = np.abs(x - x[0])
    if len(t) < 2:
        return y
    n = max(1, int(round(window / (t[1] - t[0]))))
    from numpy.lib.stride_tricks import sliding_window_view
    pad = np.concatenate([np.full(n - 1, y[0]), y])
    return sliding_window_view(pad, n).max(axis=1)


def channel_metrics(t: np.ndarray, a: np.ndarray, b: np.ndarray, early_window: float,
                    envelope_window: float, scale: float | None = None) -> dict[str, float]:
    """The total-motion metrics of one column (see the module docstring); ``scale`` overrides S."""
    S = _scale(b) if scale is None else scale
    d = a - b
    e = t <= early_window + 1e-12
    h = t <= 0.5 * t[-1] + 1e-12
    Ea = running_envelope(t, a, envelope_window)
    Eb = running_envelope(t, b, envelope_window)
    return {
        "nrms": _ratio(float(np.sqrt(np.mean(d ** 2))), S),
        "peak": _ratio(float(np.max(np.abs(d))), S),
        "early": _ratio(float(np.max(np.abs(d[e]))), _scale(b[e]) if scale is None else
                        max(_scale(b[e]), 1e-9 * S)),
        "first_half": _ratio(float(np.max(np.abs(d[h]))), S),
        "envelope": _ratio(float(np.max(np.abs(Ea - Eb))), float(np.max(Eb))),
        "scale": S,
    }


def align(t_a, A, t_b, B):
    """Interpolate B (reference, possibly on a finer grid) onto t_a; both (n, k)."""
    if len(t_a) == len(t_b) and np.allclose(t_a, t_b, rtol=0, atol=1e-9):
        return B
    return np.column_stack([np.interp(t_a, t_b, B[:, j]) for j in range(B.shape[1])])


def channel_of(column: str) -> str:
    """``sensor.b.s.rot.x`` -> ``sensor.b.s.rot``; hinge columns are their own channel."""
    head, _, last = column.rpartition(".")
    return head if last in ("x", "y", "z", "w") else column


def quantity(column: str) -> str:
    """The physical quantity of a column: ``angle`` (rad), ``rate`` (rad/s) or ``length`` (m)."""
    ch = parse_channel(channel_of(column))
    if ch.kind in ("hinge", "body"):
        return "rate" if ch.quantity == "rate" else "angle"
    return "angle" if ch.quantity == "rot" else "length"


UNITS = {"angle": "rad", "rate": "rad/s", "length": "m"}


def continuous_rotations(cols, X: np.ndarray) -> np.ndarray:
    """X (n, len(cols)) with every rotation channel made continuous in time, so that two tables
    can be differenced component by component where a body turns past half a turn: a rotation
    vector (``sensor.*.rot``, in the ball |phi| <= pi) is replaced sample after sample by the
    representative ``phi + 2 pi k phi/|phi|`` (integer k) nearest the previous one; a quaternion
    (``body.*.attitude``) by the sign nearest the previous. Tables that start in one
    representation then stay in it (a spinning hub's ``rot.z`` jumped by 2 pi and read as a
    6.28 rad flexible part). Channels that never wrap are returned unchanged."""
    X = np.array(X, float, copy=True)
    groups: dict = {}
    for j, c in enumerate(cols):
        if c.endswith((".x", ".y", ".z", ".w")) and (".rot." in c or ".attitude." in c):
            groups.setdefault(channel_of(c), {})[c.rsplit(".", 1)[1]] = j
    for g, idx in groups.items():
        if g.endswith(".rot") and all(k in idx for k in "xyz"):
            J = [idx[k] for k in "xyz"]
            P = X[:, J]
            for i in range(1, len(P)):
                p = P[i]
                n = float(np.linalg.norm(p))
                prev = float(np.linalg.norm(P[i - 1]))
                if not (np.isfinite(n) and np.isfinite(prev)) or max(n, prev) < 0.5 * np.pi:
                    continue               # far from the ball's rim: no other representative is near
                u = p / n if n > 1e-12 else P[i - 1] / prev      # (a whole turn: the axis before)
                k = np.round(float((P[i - 1] - p) @ u) / (2 * np.pi))
                P[i] = p + 2 * np.pi * k * u
            X[:, J] = P
        elif g.endswith(".attitude") and all(k in idx for k in "wxyz"):
            J = [idx[k] for k in "wxyz"]
            Q = X[:, J]
            for i in range(1, len(Q)):
                if float(Q[i] @ Q[i - 1]) < 0:
                    Q[i] = -Q[i]
            X[:, J] = Q
    return X


def comparable(column: str) -> bool:
    """False for hinge ``rigid<k>`` columns: the reference has no rigid/flexible split."""
    ch = parse_channel(channel_of(column))
    return not (ch.kind == "hinge" and ch.quantity == "rigid")


def flexible_part_defined(column: str) -> bool:
    """Whether a column's flexible part means the same in both codes. Not for ``body.<b>.*``:
    by the channel table they are the body's rigid motion, which in sadacs is the rigid solver's
    (no flexible part at all), in the reference the body's actual (floating-frame) motion; the
    flexible motion of a body is measured by its sensors. Not for hinge ``rigid<k>`` either."""
    return comparable(column) and not column.startswith("body.")


def _group_scales(cols: list[str], X: np.ndarray) -> dict[str, float]:
    """Per channel, the largest excursion among its components."""
    out: dict[str, float] = {}
    for j, c in enumerate(cols):
        g = channel_of(c)
        out[g] = max(out.get(g, 0.0), _scale(X[:, j]))
    return out


def scene_size(system) -> float:
    """The largest component size of a system (m, ``ReducedComponent.size``): the scene's length
    scale."""
    return max(float(c.size) for c in system.comps)


def scene_scales(cols: list[str], B: np.ndarray, size: float = 0.0, duration: float = 0.0) -> dict[str, float]:
    """Per quantity, the largest total excursion of the truth over its comparable columns
    (``length``: at least ``size``, m). A quantity the scene hardly moves in is measured on the
    motion it has in the others: ``angle`` at least the largest elastic displacement (``disp``
    columns) over ``size`` (the rotation such a deflection makes over the structure), ``rate`` at
    least that angle over ``duration``. Without it a scene that only translates had rotations of
    rounding (3e-14 rad) as its angle scale, read them as signal, and headlined 0.69 on them."""
    out = {q: 0.0 for q in QUANTITIES}
    out["length"] = float(size)
    disp = 0.0
    for j, c in enumerate(cols):
        if comparable(c):
            x = _scale(B[:, j])
            out[quantity(c)] = max(out[quantity(c)], x)
            if parse_channel(channel_of(c)).quantity == "disp":
                disp = max(disp, x)
    if size > 0:
        out["angle"] = max(out["angle"], disp / float(size))
    if duration > 0:
        out["rate"] = max(out["rate"], out["angle"] / float(duration))
    return out


def compare_tables(fast_df, ref_df, early_window: float, envelope_window: float = 0.5,
                   columns=None, rigid_df=None, floor_rel: float = NOISE_FLOOR_REL,
                   size: float = 0.0) -> list[dict]:
    """Metric rows (one per column) of ``fast_df`` against the truth ``ref_df`` (pandas tables,
    column ``t`` first). With ``rigid_df`` (the scene's rigid-only response on any grid), every
    row also carries the flexible-part metrics; without it the flexible part is the total. A
    ``rigid_df`` marked ``attrs["flexible"] = False`` (:func:`comparisons.compare.rigid_response`
    of a scene without flexible bodies) says the scene has no flexible part: no row has flexible
    signal, whatever the truth's difference to the rigid response (there it is the reference's
    own step error, which made a rigid chain's flexible parts "signal" at coarse steps).
    ``size`` (m): the scene's length scale for the noise floor (``scene_size``).

    The components of one vector channel (x, y, z; or w, x, y, z) share one scale: the largest
    excursion among them, so a component that does not move is measured against the motion of
    the channel, not against its own rounding noise. Row keys: ``column``, ``quantity``,
    ``comparable``, the METRICS, ``scale``, ``signal``, the FLEX_METRICS, ``flex_scale``,
    ``flex_signal`` (of the channel), ``own_signal``, ``own_flex_signal`` (of this component)."""
    cols = [c for c in (columns or fast_df.columns) if c != "t" and c in ref_df.columns]
    t = fast_df["t"].to_numpy()
    # rotations continuous in time before any interpolation or difference (continuous_rotations)
    B = align(t, None, ref_df["t"].to_numpy(), continuous_rotations(cols, ref_df[cols].to_numpy()))
    A = continuous_rotations(cols, fast_df[cols].to_numpy())
    has_flex = rigid_df is None or bool(rigid_df.attrs.get("flexible", True))
    if rigid_df is not None:
        R = align(t, None, rigid_df["t"].to_numpy(), continuous_rotations(cols, rigid_df[cols].to_numpy()))
    else:
        R = np.zeros_like(B)
    Bf = B - R
    gs, gsf = _group_scales(cols, B), _group_scales(cols, Bf)
    scene = scene_scales(cols, B, size, float(t[-1] - t[0]) if len(t) > 1 else 0.0)
    e = t <= early_window + 1e-12
    gse = _group_scales(cols, Bf[e])
    rows = []
    for j, c in enumerate(cols):
        g, q = channel_of(c), quantity(c)
        m = channel_metrics(t, A[:, j], B[:, j], early_window, envelope_window, scale=gs[g])
        d = A[:, j] - B[:, j]
        Sf = gsf[g]
        floor = floor_rel * scene[q]
        rows.append({"column": c, "quantity": q, "comparable": comparable(c), **m,
                     "signal": bool(gs[g] > floor),
                     "flex_nrms": _ratio(float(np.sqrt(np.mean(d ** 2))), Sf),
                     "flex_peak": _ratio(float(np.max(np.abs(d))), Sf),
                     "flex_early": _ratio(float(np.max(np.abs(d[e]))), max(gse[g], 1e-9 * Sf)),
                     "flex_scale": Sf, "flex_signal": bool(has_flex and Sf > floor and flexible_part_defined(c)),
                     # this component's own excursions (a figure draws only components with signal)
                     "own_signal": bool(_scale(B[:, j]) > floor),
                     "own_flex_signal": bool(has_flex and _scale(Bf[:, j]) > floor and flexible_part_defined(c))})
    return rows


def measured(rows: list[dict], flexible: bool = True) -> list[dict]:
    """The rows a headline, a gate or a matched-accuracy search may use: comparable columns with
    signal (flexible signal when ``flexible``)."""
    key = "flex_signal" if flexible else "signal"
    return [r for r in rows if r["comparable"] and r[key]]


def headline(rows: list[dict]) -> tuple[float, str, str]:
    """(value, column, metric): the worst ``flex_nrms`` over the measured rows with flexible
    signal; a scene without flexible signal: the worst total ``nrms`` over signal rows. (0, '',
    metric) when nothing carries signal."""
    flex = measured(rows, True)
    use, metric = (flex, HEADLINE_METRIC) if flex else (measured(rows, False), "nrms")
    if not use:
        return 0.0, "", metric
    r = max(use, key=lambda r: r[metric] if np.isfinite(r[metric]) else np.inf)
    return float(r[metric]), r["column"], metric


def no_signal(rows: list[dict]) -> list[str]:
    """Columns left out as "no signal": the total motion, or the flexible part where it is
    defined, below the floor."""
    return [r["column"] for r in rows if r["comparable"] and
            (not r["signal"] or (flexible_part_defined(r["column"]) and not r["flex_signal"]))]
