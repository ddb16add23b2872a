"""node_container: several bench nodes in one process, spun by one executor.

    ros2 run slosh_common node_container PACKAGE/EXECUTABLE[:NAME] [...] [--ros-args ...]

ROS 2's component-container idea for rclpy: each PACKAGE/EXECUTABLE names a node by the console
script that would run it alone (``ros2 run PACKAGE EXECUTABLE``); the container imports that
script's module and hosts its ``HOSTED`` (``node_main.Hosted``). A dotted module path instead
(``benchlib.recorder:NAME``) names a module on the Python path that has one. One process and one
executor instead of one per node: one wait per message for all of them, one DDS participant
(messages between them never leave the process), the Python start-up paid once. What is lost
is process isolation: a node that crashes takes the others with it, and one node's long
callback delays the others' (docs/architecture.md).

The ``--ros-args`` go to every node (parameter files keyed by node name reach only that node;
``/**`` keys reach all); ``:NAME`` renames one node (``-r __node:=NAME`` for it alone). Topic
remaps would apply to every node, so a graph that remaps a node's topics runs it in its own
process.
"""
import importlib
from importlib import metadata
import sys

from slosh_common.node_main import Hosted, run_nodes


class ContainerError(ValueError):
    pass


def parse_entries(argv):
    """(entries, ros_args) of the command line: entries are (package, executable, name or None)
    before ``--ros-args``; everything from ``--ros-args`` on is rclpy's."""
    if '--ros-args' in argv:
        cut = argv.index('--ros-args')
        own, ros_args = argv[:cut], argv[cut:]
    else:
        own, ros_args = list(argv), []
    entries = []
    for text in own:
        spec, _, name = text.partition(':')
        package, _, executable = spec.partition('/')
        if '/' not in spec and '.' in spec and (name or ':' not in text):
            entries.append((None, spec, name or None))     # a module path
            continue
        if not package or not executable or '/' in executable or (':' in text and not name):
            raise ContainerError(f'{text!r}: expected PACKAGE/EXECUTABLE[:NAME] or '
                                 'MODULE.PATH[:NAME]')
        entries.append((package, executable, name or None))
    if not entries:
        raise ContainerError('no node to host: give PACKAGE/EXECUTABLE[:NAME] ...')
    names = [(e[2] or e[1]) for e in entries]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ContainerError(f'a node is named twice: {", ".join(twice)}')
    return entries, ros_args


def hosted(package, executable):
    """The ``Hosted`` of the module behind console script ``executable`` of ``package`` (of the
    module ``executable`` if ``package`` is None)."""
    if package is None:
        label, module_name = executable, executable
    else:
        scripts = [ep for ep in metadata.entry_points(group='console_scripts')
                   if ep.name == executable and ep.module.split('.')[0] == package]
        if not scripts:
            raise ContainerError(f'{package}/{executable}: no such console script (is {package} '
                                 'built and its install sourced?)')
        label, module_name = f'{package}/{executable}', scripts[0].module
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ContainerError(f'{label}: cannot import {module_name} ({err})') from None
    entry = getattr(module, 'HOSTED', None)
    if not isinstance(entry, Hosted):
        raise ContainerError(f'{label} ({module_name}) cannot be hosted: its module has no '
                             'HOSTED (it runs its own loop)')
    return entry


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    try:
        entries, ros_args = parse_entries(argv)
        nodes = [hosted(package, executable) for package, executable, _ in entries]
    except ContainerError as e:
        print(f'node_container: {e}', file=sys.stderr)
        return 2
    options = [{'cli_args': ['--ros-args', '-r', f'__node:={name}']} if name else {}
               for _, _, name in entries]
    run_nodes(nodes, [sys.argv[0]] + ros_args, options)
    return 0


if __name__ == '__main__':
    sys.exit(main())
