"""Build a spacecraft in Python, slew it, and plot the response.

A rigid hub carries a flexible aluminium plate (a hex27 box mesh) on a one-axis gimbal; a
bang-bang gimbal torque slews the plate. The script runs the fast solver, prints the run's
counters, and plots the gimbal angle (total and rigid part) and the plate tip's elastic
deflection to OUT/slew.png.

    python examples/slew_in_python.py [OUT]
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import sadacs  # noqa: E402

SCENE = {
    "name": "python-slew",
    "materials": {"aluminium": {"E": 70e9, "nu": 0.33, "rho": 2700.0}},
    "components": {
        "plate": {"shape": "box", "size": [2.0, 0.2, 0.02], "corner": [0.0, -0.1, -0.01],
                  "divisions": [10, 1, 1], "element": "hex27", "material": "aluminium",
                  "fixed_interface_modes": 6, "interfaces": {"root": {"face": "x-"}},
                  "sensors": {"tip": {"point": [2.0, 0.0, 0.0]}}},
        "bus": {"shape": "rigid", "mass": 300.0, "inertia": [[50, 0, 0], [0, 50, 0], [0, 0, 50]],
                "interfaces": {"port": {"point": [0.5, 0.0, 0.0]}},
                "sensors": {"center": {"point": [0.0, 0.0, 0.0]}}},
    },
    "bodies": [{"name": "hub", "component": "bus"}, {"name": "panel", "component": "plate"}],
    "hinges": [{"name": "shoulder", "inboard": "hub.port", "outboard": "panel.root", "sequence": "123",
                "free": [False, True, False]}],
    "loads": [{"name": "drive", "kind": "gimbal_torque", "hinge": "shoulder", "axis": 2,
               "profile": {"kind": "bang_bang", "peak": 20.0, "start": 0.0, "duration": 1.0}}],
    "outputs": {"channels": ["hinge.shoulder.angle2", "hinge.shoulder.rigid2", "sensor.panel.tip.disp"]},
    "solver": {"duration": 3.0, "step": 0.005, "cutoff_hz": 30.0, "modal_damping": 0.005},
}


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    sc = sadacs.from_dict(SCENE)
    df = sadacs.run(sc)
    c = df.attrs["counters"]
    print(f"{len(df)} samples, {c.get('steps')} steps, loop {c.get('loop_s', float('nan')):.3f} s")
    fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    ax[0].plot(df["t"], df["hinge.shoulder.angle2"], label="total")
    ax[0].plot(df["t"], df["hinge.shoulder.rigid2"], "--", label="rigid part")
    ax[0].set_ylabel("gimbal angle 2 (rad)")
    ax[0].legend()
    ax[1].plot(df["t"], 1e3 * df["sensor.panel.tip.disp.z"])
    ax[1].set_ylabel("tip deflection z (mm)")
    ax[1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(out / "slew.png", dpi=100)
    print(f"final angle {df['hinge.shoulder.angle2'].iloc[-1]:.4f} rad; figure {out / 'slew.png'}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="sadacs-example-")))
