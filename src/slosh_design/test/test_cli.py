"""The design command line (./bench design ...): bad input is refused with a message that
names the problem, and the batch / analyze commands print their RESULT lines."""
import re

import pytest

from slosh_design import cli


def run(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize('argv, text', [
    (('analyze', 'no_such_controller'), "no controller file 'no_such_controller'"),
    (('batch', 'no_such_controller'), "no controller file 'no_such_controller'"),
    (('mu', '--weight', 'bogus=1'), "--weight 'bogus=1': expected NAME=VALUE with NAME one of"),
    (('mu', '--weight', 'zeta_target=abc'), "'abc' is not a number"),
    (('mu', '--weight', 'zeta_target=-1'), 'zeta_target must be positive'),
    (('batch', 'first_600L', '--fluids', 'water'), "unknown fluid models ['water']"),
    (('batch', 'first_600L', '--plants', '0'), '--plants must be >= 1'),
    (('compare-dkpy', '--iterations', '0'), 'iterations must be >= 1'),
    (('analyze', 'first_600L', 'first_1100L'), 'different cases'),
])
def test_bad_input_is_named(capsys, argv, text):
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    assert text in err


def test_batch_prints_statistics_and_result(capsys, tmp_path):
    js = tmp_path / 'b.json'
    rc, out, err = run(capsys, 'batch', 'first_600L', '--plants', '1', '--fluids', 'linear',
                       '--json', str(js))
    assert rc == 0, err
    m = re.search(r'RESULT controller=first_600L runs=1 cycles_p50=(\S+) cycles_p95=(\S+) '
                  r'cycles_max=(\S+) stroke_p50=(\S+) stroke_p95=(\S+) stroke_max=(\S+) '
                  r'violations=0', out)
    assert m, out
    assert 0.5 < float(m.group(2)) < 3.0 and 0.005 < float(m.group(5)) < 0.045
    assert js.is_file() and '"controllers"' in js.read_text()


def test_analyze_prints_margins_and_result(capsys):
    rc, out, err = run(capsys, 'analyze', 'first_600L', '--sim', '0', '--no-worst-case')
    assert rc == 0, err
    assert 'robust stability mu' in out and 'stability margin' in out
    m = re.search(r'RESULT controller=first_600L mu_rs=(\S+) stability_margin=(\S+) '
                  r'mu_rp=(\S+) worst_case_gain=nan cycles_p95=(\S+) stroke_p95=(\S+)', out)
    assert m, out
    assert float(m.group(2)) == pytest.approx(1 / float(m.group(1)), rel=2e-3)
