"""Tests import the packages' core modules from src/ (no build needed for them); the end-to-end
tests run the installed executables. Which package may import which is checked by
tests/test_package_layering.py, not by this path list."""
import sys
from pathlib import Path

root = Path(__file__).resolve().parent
PACKAGES = ('slosh_common', 'slosh_model', 'hexapod_driver', 'slosh_controller', 'slosh_sim',
            'slosh_design')
for path in [root / 'src' / pkg for pkg in PACKAGES] + [root / 'tools']:
    path = str(path)
    if path not in sys.path:
        sys.path.insert(0, path)
