"""The workspace's layering: every import points down, and each package.xml declares what the
package's code imports.

Walks the Python files of every package under src/ (modules, tests, launch files) with ``ast``,
imports inside functions included, and maps each imported top-level name to the package that
provides it.
"""
import ast
from pathlib import Path
import sys
import xml.etree.ElementTree as ET

import pytest

SRC = Path(__file__).resolve().parents[1] / 'src'

# Which workspace package's code may import which (the rule of docs/architecture.md).
MAY_IMPORT = {
    'slosh_msgs': set(),
    'slosh_common': {'slosh_msgs'},
    'slosh_model': set(),
    'hexapod_driver': {'slosh_msgs', 'slosh_common'},
    'slosh_controller': {'slosh_msgs', 'slosh_common', 'slosh_model'},
    'slosh_sim': {'slosh_msgs', 'slosh_common', 'slosh_model', 'hexapod_driver',
                  'slosh_controller'},
    'slosh_design': {'slosh_common', 'slosh_model', 'slosh_controller', 'slosh_sim'},
    'slosh_bringup': {'slosh_common', 'hexapod_driver', 'slosh_controller', 'slosh_sim'},
}
# Packages whose code must run without ROS (design machines, batch jobs).
NO_RCLPY = {'slosh_model', 'slosh_design'}
# Python modules of other ROS packages -> their package name (rosdep key).
ROS_MODULES = {
    'rclpy', 'builtin_interfaces', 'geometry_msgs', 'std_msgs', 'std_srvs', 'diagnostic_msgs',
    'lifecycle_msgs', 'rcl_interfaces', 'rosgraph_msgs', 'launch', 'launch_ros',
    'ament_index_python', 'slosh_msgs',
}
# Third-party modules with a rosdep key.
THIRD_PARTY = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
               'matplotlib': 'python3-matplotlib', 'numba': 'python3-numba'}
TOOLS = {'benchlib'}   # the bench's command line (tools/): no package may import it


def workspace_packages():
    return sorted(p.parent.name for p in SRC.glob('*/package.xml'))


def declared(package):
    root = ET.parse(SRC / package / 'package.xml').getroot()
    run = {e.text.strip() for tag in ('depend', 'exec_depend', 'build_export_depend')
           for e in root.iter(tag)}
    test = {e.text.strip() for e in root.iter('test_depend')}
    return run, test


def imported_modules(path):
    """Top-level module names a file imports (absolute imports only; relative ones stay in the
    package)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name.split('.')[0], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split('.')[0], node.lineno


def python_files(package):
    return sorted(p for p in (SRC / package).rglob('*.py') if '__pycache__' not in p.parts)


def test_every_package_is_in_the_layering_rule():
    assert set(workspace_packages()) == set(MAY_IMPORT)


@pytest.mark.parametrize('package', sorted(MAY_IMPORT))
def test_imports_point_down_and_are_declared(package):
    ours = set(MAY_IMPORT)
    run_deps, test_deps = declared(package)
    problems = []
    for path in python_files(package):
        rel = path.relative_to(SRC)
        is_test = 'test' in path.relative_to(SRC / package).parts[:1]
        deps = run_deps | (test_deps if is_test else set())
        for module, line in imported_modules(path):
            where = f'{rel}:{line}: imports {module}'
            if module in TOOLS:
                problems.append(f'{where} (tools/ is the bench, not a dependency)')
            elif module in ours and module != package:
                if module not in MAY_IMPORT[package]:
                    problems.append(f'{where}, which {package} may not import (upward or sideways)')
                elif module not in deps:
                    problems.append(f'{where}, not declared in {package}/package.xml')
            elif module in ROS_MODULES and module not in deps and module != package:
                problems.append(f'{where}, not declared in {package}/package.xml')
            elif module in THIRD_PARTY and THIRD_PARTY[module] not in deps:
                problems.append(f'{where}, {THIRD_PARTY[module]} not declared in package.xml')
            if module == 'rclpy' and package in NO_RCLPY:
                problems.append(f'{where}: {package} must run without ROS')
    assert not problems, '\n'.join(problems)


@pytest.mark.parametrize('package', sorted(MAY_IMPORT))
def test_declared_workspace_dependencies_are_allowed(package):
    run_deps, _ = declared(package)
    wrong = sorted((run_deps & set(MAY_IMPORT)) - MAY_IMPORT[package])
    assert not wrong, f'{package}/package.xml depends on {wrong}, against the layering'


def test_core_modules_of_runtime_packages_have_no_rclpy():
    """Functional core, thin shell: in the runtime packages only the node files (and slosh_common,
    the ROS plumbing) touch rclpy."""
    problems = []
    for package in ('hexapod_driver', 'slosh_controller', 'slosh_sim'):
        for path in (SRC / package / package).rglob('*.py'):
            if path.name.endswith('_node.py'):
                continue
            for module, line in imported_modules(path):
                if module == 'rclpy':
                    problems.append(f'{path.relative_to(SRC)}:{line}')
    assert not problems, 'rclpy outside node files: ' + ', '.join(problems)


def test_the_walker_sees_imports_inside_functions(tmp_path):
    """The check must not miss a lazy import (the old upward imports were inside functions)."""
    f = tmp_path / 'm.py'
    f.write_text('def f():\n    from slosh_sim import batch\n    import numpy.linalg\n')
    assert sorted(m for m, _ in imported_modules(f)) == ['numpy', 'slosh_sim']


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-q']))
