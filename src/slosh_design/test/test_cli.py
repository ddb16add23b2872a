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
    (('analyze', 'first_600L', '--weight', 'bogus=1'), "--weight 'bogus=1': expected NAME=VALUE"),
    (('batch', 'first_600L', '--fluids', 'water'), "unknown fluid models ['water']"),
    (('batch', 'first_600L', '--plants', '0'), '--plants must be >= 1'),
    (('compare-dkpy', '--iterations', '0'), 'iterations must be >= 1'),
    (('analyze', 'first_600L', 'first_1100L'), 'different cases'),
    (('reproduce', 'first_600L'), 'first_600L: the file records no design command'),
    (('mu', '--case', '600L', '--initial', 'damper_1100L'),
     '--initial damper_1100L: a controller for case 1100L, the design is for 600L'),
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


def test_reproduce_reruns_the_recorded_command(capsys, tmp_path):
    # a short design (no D-K step) written and re-made from its recorded command: the
    # same mu and order on the same checkout
    out_file = tmp_path / 'mu_short.json'
    rc, out, err = run(capsys, 'mu', '--case', '600L', '--max-iter', '0', '-o', str(out_file),
                       '--name', 'mu_short')
    assert rc == 0, err
    first = float(re.search(r'RESULT mu_peak=(\S+) order=(\d+)', out).group(1))
    rc, out, err = run(capsys, 'reproduce', str(out_file))
    m = re.search(r'RESULT reproduce=mu_short ok=True mu_recorded=(\S+) mu_now=(\S+) '
                  r'order_recorded=(\d+) order_now=(\d+)', out)
    assert rc == 0 and m, out + err
    assert float(m.group(1)) == pytest.approx(first, abs=5e-5)
    assert m.group(3) == m.group(4)


def test_blas_threads_follow_openblas_precedence():
    """OpenBLAS reads OPENBLAS_NUM_THREADS, then GOTO_NUM_THREADS, then OMP_NUM_THREADS; a
    variable that is not a positive integer is skipped; none set: every CPU of the process."""
    import os
    assert cli.blas_threads({'OMP_NUM_THREADS': '3', 'OPENBLAS_NUM_THREADS': '1'}) == 1
    assert cli.blas_threads({'OMP_NUM_THREADS': '3', 'GOTO_NUM_THREADS': '2'}) == 2
    assert cli.blas_threads({'OMP_NUM_THREADS': '3', 'OPENBLAS_NUM_THREADS': ''}) == 3
    assert cli.blas_threads({'OPENBLAS_NUM_THREADS': '0'}) == len(os.sched_getaffinity(0))
    assert cli.blas_threads({}) == len(os.sched_getaffinity(0))


def test_reproduce_runs_with_the_recorded_blas_threads(capsys, tmp_path, monkeypatch):
    """A file made with another BLAS thread count is re-made in a process with that count."""
    import json
    out_file = tmp_path / 'mu_short.json'
    monkeypatch.setenv('OPENBLAS_NUM_THREADS', '1')
    rc, out, err = run(capsys, 'mu', '--case', '600L', '--max-iter', '0', '-o', str(out_file),
                       '--name', 'mu_short')
    assert rc == 0, err
    doc = json.loads(out_file.read_text())
    assert doc['provenance']['blas_threads'] == '1'
    doc['provenance']['blas_threads'] = '2'        # as if made on a machine with 2 threads
    out_file.write_text(json.dumps(doc))
    rc, out, err = run(capsys, 'reproduce', str(out_file))
    assert 're-run in a process with 2 BLAS threads, as recorded (this one has 1)' in out
    assert re.search(r'RESULT reproduce=mu_short ok=\S+ .* blas_threads_recorded=2 '
                     r'blas_threads_now=2', out), out + err


def test_sections_keeps_the_controller_and_records_the_full_design_command(capsys, tmp_path):
    """The same matrices, the new sections, and the command that makes the file from scratch:
    the source's design command with its file-section options replaced."""
    from slosh_controller import controller_file
    from slosh_model.plant_case import load_case
    out = tmp_path / 'm.json'
    rc, text, err = run(capsys, 'sections', 'fixed_600L', '--schedule-stroke', '0.03',
                        '--engage-ramp', '0.1', '--engage-split', '-o', str(out))
    assert rc == 0, err
    src = controller_file.load(controller_file.find('fixed_600L'))
    new = controller_file.load(out)
    assert (new.a == src.a).all() and (new.d == src.d).all()
    case = load_case('600L')
    assert new.schedule == {'kind': 'stroke', 'stroke_m': 0.03,
                            'omega_rad_s': pytest.approx(case.omega0 * 0.8 ** 0.5),
                            'window_s': pytest.approx(case.period / 2),
                            'offset_window_s': pytest.approx(case.period)}
    assert new.engage == {'state_init': 'track', 'ramp_s': 0.1,
                          'split_s': pytest.approx(case.period / 2)}
    cmd = src.provenance['command']
    base = cmd.replace(' --schedule-amplitude 0.05', '')     # fixed_600L's own section option
    assert base != cmd
    assert new.provenance['command'] == (base + ' --schedule-stroke 0.03 --engage-ramp 0.1'
                                         ' --engage-split')
    assert new.provenance['sections_from']['command'] == cmd
    # and again from that file: the section options are replaced, not added
    out2 = tmp_path / 'm2.json'
    rc, text, err = run(capsys, 'sections', str(out), '--schedule-amplitude', '0.035', '-o',
                        str(out2))
    assert rc == 0, err
    assert controller_file.load(out2).provenance['command'] == base + ' --schedule-amplitude 0.035'
    assert run(capsys, 'sections', 'fixed_600L', '--engage-split', '-o', str(out2))[0] == 2
    assert run(capsys, 'sections', 'fixed_600L', '--schedule-stroke', '0.03',
               '--schedule-amplitude', '0.03', '-o', str(out2))[0] == 2


def test_initial_controller_without_the_shaping_filter_is_refused(capsys, tmp_path):
    # first_600L with a DC gain added: K / (s / (s + w)) keeps a pole at s = 0
    import control as ct
    from slosh_controller import controller_file
    K = controller_file.load(controller_file.find('first_600L')).sys_c()
    path = tmp_path / 'dc_600L.json'
    controller_file.save(controller_file.make_document(
        'dc_600L', 'first', cli._case('600L'), ct.ss(K.A, K.B, K.C, K.D + 1e-3)), path)
    rc, out, err = run(capsys, 'mu', '--case', '600L', '--initial', str(path), '--washout', '0.1')
    assert rc == 2
    assert f'--initial {path}: its controller does not contain the shaping filter' in err


def test_initial_controller_is_split_into_the_shaping_filter_and_the_synthesised_part():
    import control as ct
    import numpy as np
    from slosh_controller import controller_file
    from slosh_design.mu_design import Shaping
    case = cli._case('600L')
    shaping = Shaping(washout=0.1, washout_order=2)
    K0 = cli._initial_K0('damper_600L', case, shaping)
    K = controller_file.load(controller_file.find('damper_600L')).sys_c()
    assert K0.nstates == K.nstates - 2            # the double washout moved into F
    assert np.all(np.linalg.eigvals(K0.A).real < 0)
    F = shaping.tf(case.omega0)
    for w in case.omega0 * np.array([0.1, 1.0, 3.0]):
        want = complex(ct.evalfr(K, 1j * w))
        assert complex(ct.evalfr(K0, 1j * w) * ct.evalfr(F, 1j * w)) == \
            pytest.approx(want, rel=1e-4)
