"""The README's commands are what CI runs, and its Python example runs."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _bash_blocks(text):
    return re.findall(r"```bash\n(.*?)\n```", text, flags=re.S)


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    commands = [b.strip() for b in _bash_blocks(readme) if "pytest" in b]
    assert len(commands) == 1, commands
    assert commands[0] in ci


def _run_block(tmp_path, block, i):
    script = tmp_path / f"example{i}.py"
    script.write_text(block)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_readme_python_examples_run(tmp_path):
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)\n```", readme, flags=re.S)
    assert len(blocks) >= 1
    stat, cond = map(float, _run_block(tmp_path, blocks[0], 0).strip().splitlines()[-1].split())
    assert stat > 0 and 1.0 <= cond <= 2.0 + 1e-6
    for i, block in enumerate(blocks[1:], start=1):
        _run_block(tmp_path, block, i)


def test_readme_links_point_to_files():
    readme = (ROOT / "README.md").read_text()
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme):
        if "://" not in target:
            assert (ROOT / target).exists(), target
