"""The lint of the repository (ruff.toml: pycodestyle and pyflakes, line length 100, the rules
the ROS 2 Python style's flake8 checks), part of the suite so a violation fails it."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_ruff_finds_nothing_in_src_tools_tests():
    try:
        proc = subprocess.run([sys.executable, '-m', 'ruff', 'check', '--no-cache',
                               '--output-format', 'concise', 'src', 'tools', 'tests'],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
    except FileNotFoundError as err:
        raise AssertionError(f'cannot run ruff: {err}') from None
    if 'No module named ruff' in proc.stderr:
        raise AssertionError('ruff is not installed: ./bench setup installs the pinned version '
                             '(requirements/bench.in, constraints.txt)')
    assert proc.returncode == 0, f'ruff check failed:\n{proc.stdout}{proc.stderr}'
