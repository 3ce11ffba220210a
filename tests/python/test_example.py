"""examples/python/melting_torus.py, run as a user runs it, through both of its endings: the plot where
matplotlib is installed (scripts/setup.sh installs it), the table where it is not."""
import os
import pathlib
import subprocess
import sys

import pytest

from conftest import SOURCE_DIR

EXAMPLE = SOURCE_DIR / "examples" / "python" / "melting_torus.py"
FRAMES = 4


def run_example(cwd, hide_matplotlib=False):
    # Without matplotlib: the interpreter starts with it marked absent, so its import fails as it would.
    code = "import sys, runpy\n"
    if hide_matplotlib:
        code += "sys.modules['matplotlib'] = None\n"
    code += f"sys.argv = [{str(EXAMPLE)!r}, '{FRAMES}']\nrunpy.run_path({str(EXAMPLE)!r}, run_name='__main__')\n"
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=240,
                          env=os.environ.copy())


def test_the_example_plots_the_volume_falling_with_matplotlib(tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib.image

    done = run_example(tmp_path)
    assert done.returncode == 0, done.stderr
    png = tmp_path / "melting_torus.png"
    assert f"plot: {png}" in done.stdout
    image = matplotlib.image.imread(png)
    assert image.shape[0] > 200 and image.shape[1] > 300
    # Something was drawn: the curve and the axes are far from the white background.
    assert (image[..., :3].min(axis=2) < 0.5).sum() > 1000


def test_without_matplotlib_the_example_prints_a_table_of_a_shrinking_volume(tmp_path):
    done = run_example(tmp_path, hide_matplotlib=True)
    assert done.returncode == 0, done.stderr
    assert "matplotlib is not installed" in done.stderr
    rows = [line.split() for line in done.stdout.splitlines()[1:]]
    assert len(rows) == FRAMES
    times = [float(t) for t, _ in rows]
    volumes = [float(v) for _, v in rows]
    assert times == sorted(times) and abs(times[0] - 1 / 24) < 1e-3
    # melt_rate 0.04 m/s: the torus loses volume every frame.
    assert all(b < a for a, b in zip(volumes, volumes[1:])) and volumes[0] > 0
    assert not (pathlib.Path(tmp_path) / "melting_torus.png").exists()
