"""The README's Python example runs as written (extracted from README.md, executed in a scratch directory)."""

import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def python_example() -> str:
    """The first ```python block after the README's "## Python" heading."""
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    section = text[text.index("\n## Python\n"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_example_is_short():
    assert 10 <= len(python_example().strip().splitlines()) <= 20


@pytest.mark.slow
def test_readme_example_runs_verbatim(tmp_path):
    # one intra-op thread, as the suite (conftest.py): the example's ops are small
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, "-c", python_example()], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-2000:]
    m = re.search(r"theta RMSE ([0-9.]+) deg, falls (\d+)/8", out.stdout)
    assert m, out.stdout[-2000:]
    assert int(m.group(2)) == 0 and float(m.group(1)) < 20.0  # balanced and tracking (EIC: ~8.6 deg)
    assert (tmp_path / "gp.ckpt").is_file()
