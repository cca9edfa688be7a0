"""The geometrically exact truth of the Kane-Ryan-Banerjee spin-up beam (reference/beam_truth.py)
against the published values (REFERENCES.md).

Measured quantity: the minimum over t of the tip's transverse deflection in the rotating root
frame (``sensor.beam.tip.disp.y``) and the time of that minimum. Published: about -0.40 m
(W = 4), -0.574 m (W = 6; an independent large-deformation code: -0.5752 m with 10 elements,
-0.5724 m with 20), -0.86 m (W = 10). Each Exudyn run (20 s, h = 2e-3, 10-20 elements) costs
about 0.4-2 s (gebeam) or 2.5-5 s (ANCF) of wall time; the whole file is about 10 s. Runs go to a
per-session temporary cache, so every number here is computed, not read from an old entry.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from reference.beam_truth import COLUMNS, run_spin_up_truth, spin_up_angle, spin_up_truth_for

SPIN = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios" / "spin-up-beam.toml"
Y = "sensor.beam.tip.disp.y"


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def truth(cache, **kw):
    return run_spin_up_truth(cache_dir=cache, **kw)


def minimum(df):
    i = int(np.argmin(df[Y].to_numpy()))
    return float(df[Y].iloc[i]), float(df["t"].iloc[i])


def test_w6_matches_published_minimum(cache):
    """W = 6: min tip deflection within 1 % of -0.574 m, at 6.5-7.2 s (measured -0.57373 m at
    6.762 s); the root follows theta(t) to 1e-8 rad and the motion stays in the plane."""
    df = truth(cache)
    assert list(df.columns) == COLUMNS
    assert len(df) == 10001 and df["t"].iloc[-1] == pytest.approx(20.0)
    d, t = minimum(df)
    assert d == pytest.approx(-0.574, rel=0.01)
    assert 6.5 <= t <= 7.2
    err = np.max(np.abs(df["hinge.hub.angle3"] - spin_up_angle(df["t"], 6.0, 15.0)))
    assert err < 1e-8
    assert np.all(df["sensor.beam.tip.disp.z"] == 0.0)
    # axial: centrifugal stretch ~ rhoA W^2 L^3 / (3 EA) = 5e-4 m minus the bending shortening
    assert np.max(np.abs(df["sensor.beam.tip.disp.x"])) < 0.05


@pytest.mark.parametrize("W, published", [(4.0, -0.40), (10.0, -0.86)])
def test_other_rates_match_published_minimum(cache, W, published):
    """W = 4 and W = 10 within 3 % (measured -0.40003 m at 6.95 s, -0.85811 m at 6.45 s); each
    run about 1-2 s."""
    d, t = minimum(truth(cache, W=W))
    assert d == pytest.approx(published, rel=0.03)
    assert 6.0 <= t <= 7.5


def test_element_convergence(cache):
    """10 vs 20 gebeam elements change the minimum by < 1 % (measured 0.065 %: -0.57336 vs
    -0.57373 m; the published code: 0.49 %, -0.5752 vs -0.5724 m)."""
    d10, _ = minimum(truth(cache, n_elements=10))
    d20, _ = minimum(truth(cache))
    assert abs(d10 - d20) < 0.01 * abs(d20)


def test_gebeam_and_ancf_agree(cache):
    """Geometrically exact (Simo-Reissner) and ANCF cable elements: minima within 0.1 % (measured
    0.013 %: -0.57373 vs -0.57380 m) and whole histories within 1 mm."""
    ge = truth(cache)
    an = truth(cache, element="ancf")
    (dg, tg), (da, ta) = minimum(ge), minimum(an)
    assert abs(dg - da) < 1e-3 * abs(dg)
    assert tg == pytest.approx(ta, abs=0.02)
    assert np.max(np.abs(ge[Y] - an[Y])) < 1e-3


def test_cache_and_scenario_sampling(cache):
    """A repeated call is read from the cache (identical table); spin_up_truth_for samples at the
    scenario's output times k * solver.step up to solver.duration and its W = rate."""
    a = truth(cache, n_elements=10)
    b = truth(cache, n_elements=10)
    assert b.attrs["from_cache"] and b.attrs["key"] == a.attrs["key"]
    np.testing.assert_array_equal(a.to_numpy(), b.to_numpy())
    assert list(Path(cache, "beam_truth").glob("*.part.npz")) == []

    from sadacs.scenario import load_scenario
    sc = load_scenario(SPIN, [], "ci")          # duration 8 s, step 2e-3, W = 6
    df = spin_up_truth_for(sc, cache_dir=cache)
    h, n = sc.solver.step, int(round(sc.solver.duration / sc.solver.step))
    np.testing.assert_allclose(df["t"], h * np.arange(n + 1), rtol=0, atol=1e-12)
    full = truth(cache)                         # same W, T, step: the first 8 s coincide
    np.testing.assert_allclose(df[Y], full[Y].iloc[: n + 1], rtol=0, atol=1e-9)


def test_rejects_unknown_element():
    with pytest.raises(ValueError, match="element"):
        run_spin_up_truth(element="hex8", cache_dir=False)
