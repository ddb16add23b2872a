"""The design figures are written: three PNGs of the expected names, from precomputed mu and
runs, and a clear error without a controller."""
import numpy as np
import pytest

from slosh_controller import controller_file
from slosh_design import analysis, analysis_plots
from slosh_design.lft_model import build_design_model
from slosh_model.plant_case import load_case


@pytest.fixture(scope='module')
def dm():
    return build_design_model(load_case('600L'))


@pytest.fixture(scope='module')
def first():
    return controller_file.load(controller_file.find('first_600L')).sys_c()


def test_figures_are_written(dm, first, tmp_path):
    om = dm.omega_grid(20, 5)
    rb = analysis.robustness(dm, first, om, lower_at=1, lower_every=10)
    assert np.sum(~np.isnan(rb.rp.lower)) >= 3            # at the maximum and every 10th point
    robust = {'first': rb, 'mu full order': rb}
    runs = {'first': [{'t': np.linspace(-1, 8, 50), 'amp': np.linspace(1, 0, 50),
                       'x': np.zeros(50), 'fluid': f, 'period': 1.4, 'cycles': 1.5 + i,
                       'stroke': 0.02} for i, f in enumerate(('linear', 'pendulum'))]}
    paths = analysis_plots.figures(dm, {'first': first}, tmp_path, full=first, runs=runs,
                                   robust=robust, plants=2, omega=om)
    assert [p.name for p in paths] == ['600L_mu_design.png', '600L_controllers.png',
                                       '600L_time.png']
    for p in paths:
        assert p.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and p.stat().st_size > 20000
    with pytest.raises(ValueError, match='no controller'):
        analysis_plots.figures(dm, {}, tmp_path)
