"""The bench's ROS domain ids: two processes never hold the same one."""
import subprocess
import sys

import pytest

from benchlib import env


def test_a_held_domain_id_is_not_picked_by_another_process(monkeypatch):
    monkeypatch.setenv('BENCH_DOMAIN_RANGE', '97-98')
    ids = {env.pick_domain_id(), env.pick_domain_id()}
    assert ids == {97, 98}
    child = subprocess.run(
        [sys.executable, '-c', 'from benchlib import env; env.pick_domain_id()'],
        capture_output=True, text=True,
        env={**env.os.environ, 'PYTHONPATH': str(env.ROOT / 'tools')})
    assert child.returncode != 0 and 'no free ROS domain id in 97..98' in child.stderr
    with pytest.raises(RuntimeError, match='no free ROS domain id'):
        env.pick_domain_id()
    for domain in ids:
        env.release_domain_id(domain)
    again = env.pick_domain_id()
    assert again in ids                      # given back: free again
    env.release_domain_id(again)
