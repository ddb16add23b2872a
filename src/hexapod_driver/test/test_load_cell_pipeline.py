"""load_cell_pipeline: a known wrench through cell forces and LCEL datagrams comes out as the same
wrench, block-averaged and stamped with the newest sample; tare; every bad input dropped and
counted."""
import math

import numpy as np
import pytest

from hexapod_driver import wire
from hexapod_driver.load_cell_pipeline import LoadCellPipeline, block_size_for
from hexapod_driver.load_cells import LoadCellGeometry

PEER = ('127.0.0.1', 0)
FROM = ('127.0.0.1', 40000)


@pytest.fixture(scope='module')
def geometry():
    return LoadCellGeometry.load()


def lcel(seq, t, forces, check=True):
    return wire.encode_load_cell(seq, t, forces, check=check)


def test_block_mean_of_a_ramp_and_newest_stamp(geometry):
    pipe = LoadCellPipeline(geometry, 5, 0.001, peer=PEER)
    base = np.array([10.0, 0.0, 9000.0, 0.0, -40.0, 0.0])
    blocks = []
    for k in range(10):
        w = base + np.array([k, 0, 0, 0, 0, 0])       # Fx ramps 0..9 N
        b = pipe.feed(lcel(k, 100.0 + 0.001 * k, geometry.forces(w)), FROM)
        if b is not None:
            blocks.append(b)
    assert len(blocks) == 2
    # mean of Fx over samples 0..4 is 2, over 5..9 is 7 (box-car of a ramp = its midpoint)
    np.testing.assert_allclose(blocks[0].wrench, base + [2, 0, 0, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(blocks[1].wrench, base + [7, 0, 0, 0, 0, 0], atol=1e-9)
    assert blocks[0].time == pytest.approx(100.004) and blocks[0].sequence == 4
    assert blocks[1].time == pytest.approx(100.009) and blocks[1].sequence == 9


def test_blocks_are_aligned_on_the_sequence_counter(geometry):
    # a driver that starts listening mid-stream makes the same blocks as one that heard it all
    pipe = LoadCellPipeline(geometry, 5, 0.001, peer=PEER)
    f = geometry.forces([1.0, 0, 8000.0, 0, 0, 0])
    ends = [seq for seq in range(3, 21) if pipe.feed(lcel(seq, 1.0 + 0.001 * seq, f), FROM)]
    assert ends == [9, 14, 19]
    assert pipe.unaligned == 2           # samples 3 and 4: before the first block start


def test_tare_removes_the_static_load(geometry):
    pipe = LoadCellPipeline(geometry, 2, 0.001, peer=PEER)
    static = geometry.forces([0, 0, 8000.0, 0, 0, 0]) + np.array([1, -2, 3, 0.5, -0.5, 0])
    done = pipe.request_tare(10)
    seq = -1
    for _ in range(10):
        seq += 1
        pipe.feed(lcel(seq, float(seq + 1), static), FROM)
    assert done.is_set()
    np.testing.assert_allclose(pipe.offsets, static, atol=1e-9)
    extra = geometry.forces([25.0, 0, 0, 0, 0, 0])
    out = [pipe.feed(lcel(seq + i, float(seq + i + 1), static + extra), FROM) for i in (1, 2)]
    np.testing.assert_allclose(out[1].wrench, [25.0, 0, 0, 0, 0, 0], atol=1e-8)
    np.testing.assert_allclose(out[1].raw_forces, static + extra, atol=1e-9)


def test_low_pass_step_response(geometry):
    cutoff = 20.0
    pipe = LoadCellPipeline(geometry, 1, 0.001, lowpass_cutoff_hz=cutoff, peer=PEER)
    pipe.set_offsets(np.zeros(6))
    pipe.feed(lcel(1, 0.0, np.zeros(6)), FROM)        # filter starts at rest at 0
    step = geometry.forces([100.0, 0, 0, 0, 0, 0])
    fx = [pipe.feed(lcel(k + 2, 0.001 * (k + 1), step), FROM).wrench[0] for k in range(100)]
    tau = 1 / (2 * math.pi * cutoff)
    t = 0.001 * np.arange(1, 101)
    np.testing.assert_allclose(fx, 100.0 * (1 - np.exp(-t / tau)), atol=1e-9)


def test_bad_input_is_dropped_and_counted(geometry):
    pipe = LoadCellPipeline(geometry, 1, 0.001, max_cell_force=1e4, peer=('127.0.0.1', 0))
    ok = geometry.forces([0, 0, 1000.0, 0, 0, 0])
    assert pipe.feed(lcel(1, 1.0, ok), FROM) is not None
    assert pipe.feed(lcel(2, 1.0, ok), ('10.0.0.5', 40000)) is None           # not the peer
    assert pipe.feed(b'junk', FROM) is None                                     # malformed
    assert pipe.feed(lcel(2, 1.0, [math.nan] * 6, check=False), FROM) is None  # non-finite
    assert pipe.feed(lcel(2, -5.0, ok), FROM) is None                           # time out of range
    assert pipe.feed(lcel(1, 1.0, ok), FROM) is None                            # duplicate
    assert pipe.feed(lcel(2, 1.0, [2e4] + [0] * 5), FROM) is None               # out of range
    assert pipe.feed(lcel(5, 1.0, ok), FROM) is not None                        # gap: accepted
    c = pipe.counters()
    assert ((c['dropped_peer'], c['dropped_malformed'], c['dropped_sequence'], c['dropped_range'])
            == (1, 3, 1, 1))
    assert c['sequence_lost'] == 3 and c['accepted'] == 2
    assert 'beyond' in pipe.last_error


def test_block_size_for():
    assert block_size_for(1000.0, 200.0) == 5
    assert block_size_for(1000.0, 500.0) == 2
    with pytest.raises(ValueError, match='integer multiple'):
        block_size_for(1000.0, 300.0)
