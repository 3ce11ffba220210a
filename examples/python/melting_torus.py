"""A melting torus set up from Python (scenes/melting_torus.json, built here as a dict), stepped frame by
frame, its volume plotted against time: melting_torus.png in the current directory with matplotlib, a
table without.

    PYTHONPATH=build/python /usr/bin/python3 examples/python/melting_torus.py [FRAMES]
"""
import pathlib
import sys

import meltburn

scene = {
    "name": "melting_torus",
    "fps": 24,
    "frames": int(sys.argv[1]) if len(sys.argv) > 1 else 48,
    "fluid": {"size": [1.0, 1.0, 1.0], "resolution": 16, "boundary": {"y+": "open"}},
    "solids": [
        {
            "name": "torus",
            "shape": {"type": "torus", "center": [0.5, 0.5, 0.5], "axis": [0, 1, 0], "radius": 0.3, "minor_radius": 0.1},
            "lattice_spacing": 0.04,
            "refinement_levels": 2,
            "melt_rate": 0.04,  # m/s along the normal: the tube (0.1 m) is gone after 2.5 s
            "temperature": 273.15,
        }
    ],
}

sim = meltburn.Simulation(meltburn.Scene.from_dict(scene))
sim.on_frame(lambda report: print(f"frame {report['frame']}/{scene['frames']}", end="\r", file=sys.stderr))
times, volumes = [], []
for _ in range(scene["frames"]):
    report = sim.step_frame()
    times.append(report["time"])
    volumes.append(report["solid_volume"]["torus"])
print(file=sys.stderr)

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    print("time_s  volume_m3")
    for t, v in zip(times, volumes):
        print(f"{t:6.3f}  {v:.6f}")
    print("(matplotlib is not installed: apt-get install python3-matplotlib for the plot)", file=sys.stderr)
else:
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(times, volumes, marker=".")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("torus volume (m$^3$)")
    ax.set_title("melting torus, melt_rate 0.04 m/s")
    out = pathlib.Path("melting_torus.png").resolve()
    fig.savefig(out, dpi=100, bbox_inches="tight")
    print(f"plot: {out}")
