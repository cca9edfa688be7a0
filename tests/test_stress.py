"""The stress suite runs as one command and its mathematical cases hold: geometric similarity
(hub-plate scaled to 10 mm and 100 m repeats its frequencies x size and its histories) and the
pre-run sampled-loop check predicting which closed-loop runs diverge."""
import json
import subprocess
import sys


def test_stress_subset_runs_and_holds(tmp_path):
    r = subprocess.run([sys.executable, "-m", "comparisons.stress", "--only", "scale", "--only", "sampled",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = json.loads((tmp_path / "stress.json").read_text())
    assert (tmp_path / "stress.md").is_file()
    scale = [x for x in rows if x["case"] == "scale" and "scaled" in x["what"]]
    assert len(scale) == 2 and all(x["sadacs"] == "similar (held)" for x in scale), scale
    sampled = [x for x in rows if x["case"] == "sampled"]
    assert sampled and all("as predicted" in x["sadacs"] for x in sampled), sampled
    assert any("stopped" in x["sadacs"] for x in sampled) and any(x["sadacs"].startswith("ran") for x in sampled)
