"""The process environment of bench runs: the colcon install space, localhost-only discovery and
a ROS domain of the run's own."""
import fcntl
import os
from pathlib import Path
import random
import subprocess
import tempfile

ROOT = Path(__file__).resolve().parents[2]
INSTALL = ROOT / 'install'
VENV = ROOT / '.venv'
DOMAIN_RANGE = (1, 101)   # ids whose Fast DDS ports stay below the ephemeral range


def domain_range():
    """The ids this process may pick from: BENCH_DOMAIN_RANGE='a-b' (inclusive) narrows it, so
    that people sharing a machine keep their runs apart; else DOMAIN_RANGE."""
    spec = os.environ.get('BENCH_DOMAIN_RANGE', '')
    if not spec:
        return DOMAIN_RANGE
    try:
        low, high = (int(v) for v in spec.split('-'))
    except ValueError:
        raise RuntimeError(f'BENCH_DOMAIN_RANGE={spec!r}: expected two ids like 10-19') from None
    if not DOMAIN_RANGE[0] <= low <= high < DOMAIN_RANGE[1]:
        raise RuntimeError(f'BENCH_DOMAIN_RANGE={spec!r}: ids must lie in {DOMAIN_RANGE[0]}..'
                           f'{DOMAIN_RANGE[1] - 1}')
    return low, high + 1

_install_env = None


def install_env():
    """os.environ plus what install/setup.bash adds (read once by sourcing it in bash)."""
    global _install_env
    if _install_env is None:
        setup = INSTALL / 'setup.bash'
        if not setup.is_file():
            raise RuntimeError(f'{setup} is missing: run ./bench setup')
        out = subprocess.run(['bash', '-c', f'source "{setup}" >/dev/null && env -0'],
                             check=True, capture_output=True).stdout
        _install_env = dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)
        # the venv is the underlay (like /opt/ros/jazzy): its share/ holds std_msgs & co.
        prefixes = [p for p in _install_env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
        if str(VENV) not in prefixes:
            _install_env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes + [str(VENV)])
    return dict(_install_env)


_HELD_DOMAINS = {}          # domain id -> its open lock file (held until this process ends)


def _lock(domain):
    """The domain's lock file, opened and locked (``flock``, in the temp directory), or None
    if another process holds it."""
    lock = open(Path(tempfile.gettempdir()) / f'slosh-bench-domain-{domain}.lock', 'w')
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        return None
    return lock


def domain_id_free(domain):
    """Whether no bench process, this one included, holds ``domain`` now."""
    if domain in _HELD_DOMAINS:
        return False
    lock = _lock(domain)
    if lock is None:
        return False
    lock.close()
    return True


def pick_domain_id(seed=None):
    """A domain id for one run that no other bench process on this machine holds: ids are tried
    in a random order and the first whose lock file (``flock``, in the temp directory) is free
    is taken and held until this process ends. Random picks alone collided now and then (two
    graphs in one domain talk to each other's nodes)."""
    rng = random.Random(seed if seed is not None
                        else os.getpid() ^ int.from_bytes(os.urandom(4), 'little'))
    ids = list(range(*domain_range()))
    rng.shuffle(ids)
    for domain in ids:
        if domain in _HELD_DOMAINS:
            continue
        lock = _lock(domain)
        if lock is None:
            continue
        _HELD_DOMAINS[domain] = lock
        return domain
    raise RuntimeError(f'no free ROS domain id in {ids and min(ids)}..{ids and max(ids)}: other '
                       'bench runs hold them all (BENCH_DOMAIN_RANGE widens or moves the range)')


def release_domain_id(domain):
    """Give a picked id back before this process ends (its runs are over)."""
    lock = _HELD_DOMAINS.pop(domain, None)
    if lock is not None:
        lock.close()


def ros_env(domain_id, extra=None):
    env = install_env()
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    env['PYTHONPATH'] = os.pathsep.join(
        [str(ROOT / 'tools')] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    if extra:
        env.update(extra)
    return env


def apply_to_this_process(domain_id):
    """Make rclpy in this very process join the run's domain on localhost."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
