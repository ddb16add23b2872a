"""The free-surface report: the recorder against the model it records, the PNG, and the replay
of a 100 Hz acceleration record against the direct run."""
import math

import numpy as np
import pytest

from slosh_model.plant_case import load_case
from slosh_sim.fluid_multimodal import FluidModelError, MultimodalCylinder
from slosh_sim.fluid_multimodal_plots import (SurfaceRecorder, plot_surface_report,
                                              replay_surface_report)

DT = 1e-3


def run(model, accel, seconds):
    """Step like the rig does, ``accel(t)`` held over each step."""
    for i in range(int(round(seconds / DT))):
        model.step(DT, accel(i * DT))


def test_surface_report_png(tmp_path):
    case = load_case('600L')
    model = MultimodalCylinder(case)
    recorder = SurfaceRecorder(model, snapshot_times=(0.5, 1.5, 2.5))
    for i in range(2600):
        model.step(DT, 1.0 if i < 1500 else 0.0)
        recorder.sample((i + 1) * DT, acceleration=1.0 if i < 1500 else 0.0)
    path = plot_surface_report(recorder, tmp_path / 'surface.png', title='600L pulse')
    data = path.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 20000
    assert len(recorder.snapshots) == 3
    highest = max(max(abs(w) for w in recorder.wall), max(abs(w) for w in recorder.wall_opposite))
    assert highest == pytest.approx(model.max_wall_elevation, rel=0.02)
    assert recorder.wall[-1] == pytest.approx(float(model.wall_elevation(0.0)), rel=1e-9)


def test_replay_of_a_100_hz_acceleration_record_matches_the_direct_run(tmp_path):
    """The drive's smooth acceleration recorded at 100 Hz and replayed at 1 kHz gives the wall
    height of the direct run (a 2 s raised-cosine pulse) within 1 %."""
    case = load_case('600L')

    def accel(t):
        return 0.8 * math.sin(math.pi * t / 2.0) ** 2 if t < 2.0 else 0.0
    direct = MultimodalCylinder(case)
    run(direct, lambda t: accel(t + 0.5 * DT), 3.0)
    times = np.arange(0.0, 3.0 + 1e-9, 0.01)
    path, rec = replay_surface_report(case, times, [accel(t) for t in times],
                                      tmp_path / 'replay.png', snapshot_times=(1.0, 2.0))
    assert path.read_bytes()[:4] == b'\x89PNG' and len(rec.snapshots) == 2
    assert rec.wall[-1] == pytest.approx(float(direct.wall_elevation(0.0)), rel=0.01, abs=1e-4)
    with pytest.raises(FluidModelError, match='increasing'):
        replay_surface_report(case, [0.0, 0.0], [1.0, 1.0], tmp_path / 'x.png')
