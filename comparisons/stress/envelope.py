"""The validity envelope: the fast solver's error against the ratios that govern its
approximations, measured on grids where the truth is known.

* **Spin-up beam** (Kane-Ryan-Banerjee): the spin rate W varied; truth: the geometrically exact
  beam (``reference.beam_truth``). The method has no geometric stiffening, so its error grows
  with (angular rate / first flexible frequency)^2: the ratio where the flexible-part error of
  the tip deflection passes 5 % calibrates :data:`sadacs.simulate.ENVELOPE_RATE_RATIO`.
* **Slew rate x flexibility** (hub-plate): bang-bang peak torque x plate thickness; truth: the
  Exudyn reference at a converged step (its error bar from one halving).

Each row: the case, its indicators as the run's monitor computes them (``rate_ratio``,
``flex_rotation_rad``), the flexible-part error (``flex_nrms`` of the worst channel), the truth's
error bar, and whether the run warned.
"""
from __future__ import annotations

import numpy as np

SPIN = "comparisons/scenarios/spin-up-beam.toml"
HUB = "comparisons/scenarios/hub-plate.toml"


def spin_up_grid(rates=(1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0), variant="ci", cache_dir=None, progress=print):
    """Rows over the spin rate W (rad/s) of the spin-up beam."""
    import sadacs
    from comparisons.compare import rigid_response
    from comparisons.metrics import compare_tables
    from reference.beam_truth import spin_up_truth_for
    rows = []
    from sadacs.scene import spin_up_reached
    for W in rates:
        sc = sadacs.load(SPIN, variant=variant, overrides=[f"controllers.spin.command.rate={W}"])
        # the rate the run reaches: a row of a run shorter than the spin-up must not read as W's
        cmd, reached = spin_up_reached(sc)
        case = f"W={W:g}" + ("" if reached >= W * (1 - 1e-9) else
                             f" (reaches {reached:.3g} rad/s: {sc.solver.duration:g} s of the "
                             f"{cmd.start + cmd.duration:g} s spin-up)")
        try:
            df = sadacs.run(sc, cache_dir)
        except sadacs.SimulationFailed as e:       # left the linear model: a result of the grid
            rows.append({"grid": "spin-up", "case": case, "W": W, "reached": reached, "stopped": e.cause[:120],
                         "stopped_at": e.time})
            if progress:
                progress(f"spin-up W={W:g}: stopped at t = {e.time:.3g} s ({e.where})")
            continue
        env = df.attrs["counters"]["envelope"]
        t1 = spin_up_truth_for(sc, step=2e-3, cache_dir=cache_dir)
        t2 = spin_up_truth_for(sc, step=1e-3, cache_dir=cache_dir)
        rigid_df, _ = rigid_response(sc, cache_dir)
        cols = [c for c in t2.columns if c.startswith("sensor.")]
        err = {r["column"]: r for r in compare_tables(df, t2, 0.5, columns=cols, rigid_df=rigid_df)}
        bar = {r["column"]: r["flex_nrms"] / 3.0 for r in compare_tables(t1, t2, 0.5, columns=cols, rigid_df=rigid_df)}
        col = "sensor.beam.tip.disp.y"
        row = {"grid": "spin-up", "case": case, "W": W, "reached": reached, **env, "flex_nrms": err[col]["flex_nrms"],
               "column": col, "truth_error": bar[col], "warned": bool(df.attrs.get("warnings"))}
        rows.append(row)
        if progress:
            progress(f"spin-up W={W:g}: ratio {env['rate_ratio']:.3f} error {row['flex_nrms']:.4f} (bar {bar[col]:.2g})")
    return rows


def fit_threshold(rows, level: float = 0.05) -> float:
    """The rate ratio where a power-law fit error = c ratio^p of the rows reaches ``level``."""
    x = np.array([r["rate_ratio"] for r in rows])
    y = np.array([r["flex_nrms"] for r in rows])
    ok = (x > 0) & (y > 0)
    p, lc = np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)
    return float(np.exp((np.log(level) - lc) / p)), float(p)
