"""Error metrics between a fast-solver history and the reference (all named and documented).

Every metric compares one column ``a`` (sadacs) with the same column ``b`` of the reference at
its converged step, on the common sample times, and is normalised by the reference's own
excursion ``S = max_t |b(t) - b(0)|`` (so an angle that starts at a locked offset is measured
by how far it moves, not by the offset), taken over all components of a vector channel:

* ``nrms``     : ``RMS_t(a - b) / S`` over the whole history.
* ``peak``     : ``max_t |a - b| / S``.
* ``early``    : ``max |a - b| / max |b - b(0)|`` over the early window ``[0, T_e]`` (the paper's
  fig. 6 "triangular excursion": the first flexible response to the torque pulse).
* ``envelope`` : ``max_t |E_a - E_b| / max E_b`` with ``E`` the running maximum of ``|x - x(0)|``
  over windows of ``W`` seconds: insensitive to the phase drift of long undamped vibration.
* ``first_half``: ``max |a - b| / S`` over the first half of the run (gimbal-angle criterion).

Values are dimensionless; ``inf`` means the reference does not move (S = 0) but sadacs does.
"""
from __future__ import annotations

import numpy as np

METRICS = ("nrms", "peak", "early", "first_half", "envelope")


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
    """All metrics of one column (see the module docstring); ``scale`` overrides S."""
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


def compare_tables(fast_df, ref_df, early_window: float, envelope_window: float = 0.5,
                   columns=None) -> list[dict]:
    """Metric rows (one per column) between two output tables (pandas, column ``t`` first).

    The components of one vector channel (x, y, z; or w, x, y, z) share one scale: the largest
    excursion among them, so a component that does not move is measured against the motion of
    the channel, not against its own rounding noise."""
    cols = [c for c in (columns or fast_df.columns) if c != "t" and c in ref_df.columns]
    t = fast_df["t"].to_numpy()
    B = align(t, None, ref_df["t"].to_numpy(), ref_df[cols].to_numpy())
    group_scale: dict[str, float] = {}
    for j, c in enumerate(cols):
        g = channel_of(c)
        group_scale[g] = max(group_scale.get(g, 0.0), _scale(B[:, j]))
    rows = []
    for j, c in enumerate(cols):
        m = channel_metrics(t, fast_df[c].to_numpy(), B[:, j], early_window, envelope_window,
                            scale=group_scale[channel_of(c)])
        rows.append({"column": c, **m})
    return rows
