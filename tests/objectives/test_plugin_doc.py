"""docs/plugin.md: its examples run, and show what the page says: a plain CNN under a prediction loss stays at
the point-mass statistic r_N(0) (and the regulariser warns once), the same CNN + MLPProjector does not."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "plugin.md"
RESULT = re.compile(r"projector=(True|False): statistic ([\d.]+) \(point mass ([\d.]+)\), embedding std ([\d.]+)")


def _blocks():
    return re.findall(r"```python\n(.*?)\n```", PAGE.read_text(), flags=re.S)


def _run(tmp_path, block, i):
    script = tmp_path / f"plugin{i}.py"
    script.write_text(block)
    # one thread: the page's timings, and the 200 steps stay within seconds on a shared CPU
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    return out


def test_the_page_has_its_examples():
    assert len(_blocks()) == 2


def test_a_plain_cnn_stays_collapsed_without_the_projector_and_spreads_with_it(tmp_path):
    out = _run(tmp_path, _blocks()[0], 0)
    results = {m[0]: tuple(map(float, m[1:])) for m in RESULT.findall(out.stdout)}
    assert set(results) == {"True", "False"}, out.stdout
    stat, point_mass, std = results["False"]
    assert point_mass == pytest.approx(0.40205 * 64, abs=0.01)  # r_N(0) at N = 64
    # seeds 0-7 measured 25.72-25.73 and std 0.005-0.012: still at the point mass after 200 steps
    assert stat >= 0.99 * point_mass and std < 0.05
    stat, point_mass, std = results["True"]
    # seeds 0-7 measured 5.39-6.84 (0.21-0.27 r_N(0)) and std 0.66-0.70
    assert stat < 0.5 * point_mass and std > 0.4
    # the plain run's first call warns, once; the projector run never sits at the point mass
    assert out.stderr.count("the embeddings have collapsed") == 1, out.stderr
    assert "r_N(0) = 25.73 (N = 64)" in out.stderr


def test_the_padding_example_counts_each_time_steps_valid_rows(tmp_path):
    lines = _run(tmp_path, _blocks()[1], 1).stdout.strip().splitlines()
    counts = [int(c) for c in re.search(r"valid rows per time step: \[(.*)\]", "\n".join(lines)).group(1).split(",")]
    assert counts[0] == 16 and min(counts) >= 2 and min(counts) < 16  # short episodes are padded at the end
    assert 0.0 < float(lines[-1]) < 0.40205 * 16  # a spread batch: far below its point mass
