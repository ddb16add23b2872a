"""The bench's ROS domain ids: two processes never hold the same one."""
import subprocess
import sys

import pytest

from benchlib import env


def _free_pair():
    """Two neighbouring ids that neither this process (the suite's runs before this test keep
    theirs) nor another one holds now."""
    lo, hi = env.DOMAIN_RANGE
    for a in range(hi - 2, lo - 1, -1):
        if env.domain_id_free(a) and env.domain_id_free(a + 1):
            return a, a + 1
    pytest.skip('no two neighbouring domain ids free on this machine')


def test_a_held_domain_id_is_not_picked_by_another_process(monkeypatch):
    a, b = _free_pair()
    monkeypatch.setenv('BENCH_DOMAIN_RANGE', f'{a}-{b}')
    ids = {env.pick_domain_id(), env.pick_domain_id()}
    assert ids == {a, b}
    child = subprocess.run(
        [sys.executable, '-c', 'from benchlib import env; env.pick_domain_id()'],
        capture_output=True, text=True,
        env={**env.os.environ, 'PYTHONPATH': str(env.ROOT / 'tools')})
    assert child.returncode != 0 and f'no free ROS domain id in {a}..{b}' in child.stderr
    with pytest.raises(RuntimeError, match='no free ROS domain id'):
        env.pick_domain_id()
    for domain in ids:
        env.release_domain_id(domain)
    again = env.pick_domain_id()
    assert again in ids                      # given back: free again
    env.release_domain_id(again)
