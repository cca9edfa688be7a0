"""The mode-update study's measures (comparisons.update_study): when the drive ends, and the rms
of a channel's flexible part after it."""
from __future__ import annotations

import numpy as np
import pandas as pd

from comparisons.compare import drive_end
from comparisons.update_study import vibration_rms
from sadacs.scenario import load_scenario


def test_drive_ends_with_the_last_load_profile():
    sc = load_scenario("comparisons/scenarios/paper-chain4.toml", variant="ci")
    # pitch 0 - 4 s, roll3 1 - 4 s
    assert drive_end(sc) == 4.0
    later = load_scenario("comparisons/scenarios/paper-chain4.toml", ["loads.1.profile.start=1.5"], variant="ci")
    assert drive_end(later) == 4.5


def test_vibration_rms_is_the_flexible_part_after_the_drive_only():
    t = np.linspace(0.0, 10.0, 100001)
    rigid = 0.3 * t ** 2                              # the rigid-only response, taken out
    a, f = 2e-5, 3.0
    flex = np.where(t >= 4.0, a * np.sin(2 * np.pi * f * t), 1.0)   # large before the drive ends
    df = pd.DataFrame({"t": t, "c": rigid + flex})
    rdf = pd.DataFrame({"t": t[::10], "c": rigid[::10]})            # on a coarser grid: interpolated
    got = vibration_rms(df, rdf, "c", 4.0)
    np.testing.assert_allclose(got, a / np.sqrt(2), rtol=1e-3)
