"""The scripts in examples/ run (small sizes, plots into a temporary directory)."""
import os
import subprocess
import sys

import pytest

import psys

pytest.importorskip("matplotlib")

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "..", "examples")
RUNS = {
    "energy_octagon.py": ["--duration", "0.5"],
    "scaling_sweep.py": ["--n", "64,100", "--steps", "2", "--threads", "1"],
    "stability_sweep.py": ["--duration", "0.2", "--points", "4"],
    "drag_particle.py": ["--seconds", "0.5"],
}


def test_every_example_is_listed():
    assert sorted(f for f in os.listdir(EXAMPLES) if f.endswith(".py")) == sorted(RUNS)


@pytest.mark.parametrize("script", sorted(RUNS))
def test_example_runs(tmp_path, script):
    args = [sys.executable, os.path.join(EXAMPLES, script), *RUNS[script]]
    if script != "stability_sweep.py":  # the others plot
        args += ["--out", str(tmp_path / "plot.png")]
    # The package these tests import, wherever it is (the build tree, an install).
    path = os.path.dirname(os.path.dirname(os.path.abspath(psys.__file__)))
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": path}
    p = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, env=env)
    assert p.returncode == 0, p.stderr
    if "--out" in args:
        assert (tmp_path / "plot.png").stat().st_size > 0


def _python_snippets(doc):
    text = open(os.path.join(os.path.dirname(__file__), "..", "..", "docs", doc)).read()
    blocks, inside = [], None
    for line in text.splitlines():
        if inside is None and line.strip() == "```python":
            inside = []
        elif inside is not None and line.strip() == "```":
            blocks.append("\n".join(inside) + "\n")
            inside = None
        elif inside is not None:
            inside.append(line)
    return blocks


@pytest.mark.parametrize("index", range(len(_python_snippets("python.md"))))
def test_the_python_docs_snippets_run_as_scripts(tmp_path, index):
    """Each ```python block of docs/python.md, saved as a script and run as a
    user would (a Dask LocalCluster's workers re-import it: the main guard)."""
    pytest.importorskip("distributed")
    script = tmp_path / f"snippet{index}.py"
    script.write_text(_python_snippets("python.md")[index])
    path = os.path.dirname(os.path.dirname(os.path.abspath(psys.__file__)))
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": path}
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, env=env,
                       timeout=600)
    assert p.returncode == 0, p.stderr
