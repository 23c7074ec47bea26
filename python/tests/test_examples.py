"""The examples in examples/python run and write their figures; the README's
Python block (after the marker <!-- python-example -->) is
python/README_example.py and runs from the repository root."""

import os
import re
import subprocess
import sys

import pytest

EXAMPLES = [("lasa_reverse.py", ["lasa_reverse.png"], True),
            ("control_loop.py", ["control_loop.png", "control_loop_speed.png"], False),
            ("tune_velocity_limit.py", ["tune_velocity_limit.png"], True)]


@pytest.mark.parametrize("script, figures, needs_data", EXAMPLES)
def test_example(repo, tmp_path, script, figures, needs_data, request):
    if needs_data:
        request.getfixturevalue("data_dir")
    r = subprocess.run([sys.executable, os.path.join(repo, "examples", "python", script), str(tmp_path)],
                       capture_output=True, text=True, cwd=repo)
    assert r.returncode == 0, r.stderr
    for f in figures:
        p = tmp_path / f
        assert p.exists() and p.stat().st_size > 10_000, f
        assert open(p, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def readme_block(repo):
    text = open(os.path.join(repo, "README.md")).read()
    marker = "<!-- python-example -->"
    assert marker in text, f"README.md has no {marker} marker: paste python/README_example.py after it"
    m = re.search(r"```python\n(.*?)```", text[text.index(marker):], re.S)
    assert m, f"no ```python block after {marker} in README.md"
    return m.group(1)


def test_readme_example_file_runs(repo):
    # run as the README block runs (python -c from the root): running the
    # file by path would put python/, the package's sources, first on sys.path
    code = open(os.path.join(repo, "python", "README_example.py")).read()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=repo)
    assert r.returncode == 0, r.stderr


def test_readme_block_is_the_example_and_runs(repo):
    block = readme_block(repo)
    assert block.strip() == open(os.path.join(repo, "python", "README_example.py")).read().strip()
    r = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True, cwd=repo)
    assert r.returncode == 0, r.stderr
