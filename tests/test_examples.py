"""The scripts in examples/ run as a user would run them (and produce what they say)."""
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("script, product", [("import_matrix_market.py", "boom_M.mtx"),
                                             ("slew_in_python.py", "slew.png")])
def test_example_runs(script, product, tmp_path):
    r = subprocess.run([sys.executable, str(EXAMPLES / script), str(tmp_path)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (tmp_path / product).is_file()
    assert r.stdout.strip()
