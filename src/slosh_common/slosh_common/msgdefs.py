"""ROS 2 message definitions in the concatenated `ros2msg` form that MCAP schemas (and
ros2 bag / Foxglove) use: the message's own .msg text, then each nested type once."""
import os
from pathlib import Path
import re

BUILTINS = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
            'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
SEPARATOR = '=' * 80


def _prefixes():
    return [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def msg_file(package, name):
    for prefix in _prefixes():
        path = prefix / 'share' / package / 'msg' / f'{name}.msg'
        if path.is_file():
            return path
    raise FileNotFoundError(f'no definition of {package}/msg/{name} in AMENT_PREFIX_PATH')


def _field_types(text, package):
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or '=' in line.split()[0] or (len(line.split()) > 2 and '=' in line):
            continue
        base = re.sub(r'(\[.*\]|<=\d+)$', '', line.split()[0])
        base = re.sub(r'<=\d+', '', base)
        if base in BUILTINS:
            continue
        if base == 'Header':
            yield 'std_msgs', 'Header'
        elif '/' in base:
            pkg, name = base.split('/')[0], base.split('/')[-1]
            yield pkg, name
        else:
            yield package, base


def definition(type_name):
    """'geometry_msgs/msg/WrenchStamped' -> the concatenated definition text."""
    package, _, name = type_name.split('/')
    main = msg_file(package, name).read_text()
    parts, seen, queue = [main.rstrip('\n')], set(), list(_field_types(main, package))
    while queue:
        pkg, dep = queue.pop(0)
        if (pkg, dep) in seen:
            continue
        seen.add((pkg, dep))
        text = msg_file(pkg, dep).read_text()
        parts.append(f'{SEPARATOR}\nMSG: {pkg}/{dep}\n{text.rstrip()}')
        queue.extend(_field_types(text, pkg))
    return '\n'.join(parts) + '\n'
