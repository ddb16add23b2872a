"""wire: byte layout against hand-packed references, round trips, refusal of every malformed
datagram with DatagramError, and (hypothesis) nothing but DatagramError for arbitrary bytes."""
import math
import struct

import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

from hexapod_driver import wire
from hexapod_driver.wire import DatagramError


def test_sizes_match_the_documented_tables():
    # header 4 + 2 + 4 + 8 = 18; LCEL + 6*8; HXSP + 4*8; HXFB + 3*8 + 4 + 1
    assert ((wire.HEADER_SIZE, wire.LOAD_CELL_SIZE, wire.SETPOINT_SIZE, wire.FEEDBACK_SIZE)
            == (18, 66, 50, 47))


def test_load_cell_bytes_match_the_documented_example():
    data = wire.encode_load_cell(3, 1.5, [1, 2, 3, 4, 5, 6])
    expected = bytes.fromhex(
        '4c43454c' '0100' '03000000' '000000000000f83f'
        '000000000000f03f' '0000000000000040' '0000000000000840'
        '0000000000001040' '0000000000001440' '0000000000001840')
    assert data == expected


def test_feedback_layout_by_offsets():
    data = wire.encode_feedback(0xA1B2C3D4, 10.25, -0.01, 0.2, -3.0, 77, wire.STATUS_FAULT)
    assert data[:4] == b'HXFB'
    assert int.from_bytes(data[4:6], 'little') == 1
    assert int.from_bytes(data[6:10], 'little') == 0xA1B2C3D4
    assert struct.unpack('<d', data[10:18])[0] == 10.25
    assert struct.unpack('<3d', data[18:42]) == (-0.01, 0.2, -3.0)
    assert int.from_bytes(data[42:46], 'little') == 77
    assert data[46] == 2


def test_setpoint_layout_by_offsets():
    data = wire.encode_setpoint(5, 100.0, 0.01, -0.02, 0.5, 99.995)
    assert data[:4] == b'HXSP' and len(data) == 50
    assert struct.unpack('<4d', data[18:50]) == (0.01, -0.02, 0.5, 99.995)


def test_round_trips():
    lc = wire.LoadCellDatagram(7, 1.7e9, (-2000.5, 1, 2, 3, 4, 5.5))
    assert wire.decode(lc.encode()) == lc
    sp = wire.SetpointDatagram(wire.SEQUENCE_MODULUS - 1, 1.7e9, 0.04, -0.3, 2.9, 1.7e9 - 0.004)
    assert wire.decode_setpoint(sp.encode()) == sp
    fb = wire.FeedbackDatagram(1, 2.0, 0.0, 0.0, 0.0, 12345, wire.STATUS_LIMIT)
    assert wire.decode_feedback(bytearray(fb.encode())) == fb
    assert wire.decode_feedback(memoryview(fb.encode())) == fb


def good():
    return wire.encode_load_cell(1, 2.0, [0.0] * 6)


@pytest.mark.parametrize('data, words', [
    (good()[:-1], 'wrong size 65'),
    (good() + b'\0', 'wrong size 67'),
    (b'', 'wrong size 0'),
    (b'LCEX' + good()[4:], 'wrong magic'),
    (good()[:4] + b'\x02\x00' + good()[6:], 'version 2'),
    (wire.encode_load_cell(1, 2.0, [0, 0, math.nan, 0, 0, 0], check=False),
     r'forces\[2\] is not finite'),
    (wire.encode_load_cell(1, math.inf, [0] * 6, check=False), 'time is not finite'),
    (wire.encode_setpoint(1, 2.0, 0, 0, 0, 0)[:-1], 'wrong size'),
    ('a string', 'bytes-like'),
    (None, 'bytes-like'),
])
def test_refusals_name_the_problem(data, words):
    with pytest.raises(DatagramError, match=words):
        wire.decode_load_cell(data)


def test_setpoint_and_feedback_refusals():
    with pytest.raises(DatagramError, match='velocity is not finite'):
        wire.decode_setpoint(wire.encode_setpoint(1, 2.0, 0, math.nan, 0, 0, check=False))
    with pytest.raises(DatagramError, match='unknown status 9'):
        wire.decode_feedback(wire.encode_feedback(1, 2.0, 0, 0, 0, 0, 9, check=False))
    with pytest.raises(DatagramError, match='wrong size 50'):
        wire.decode_feedback(wire.encode_setpoint(1, 2.0, 0, 0, 0, 0))   # wrong kind: 50 B
    with pytest.raises(DatagramError, match='wrong magic'):
        wire.decode_feedback(b'HXSP' + wire.encode_feedback(1, 2.0, 0, 0, 0, 0)[4:])
    with pytest.raises(DatagramError, match='unknown magic'):
        wire.decode(b'ABCD' + bytes(62))


def test_encoders_refuse_what_decoders_refuse():
    with pytest.raises(DatagramError, match='position is not finite'):
        wire.encode_setpoint(1, 0.0, math.inf, 0, 0)
    with pytest.raises(DatagramError, match='outside u32'):
        wire.encode_load_cell(2 ** 32, 0.0, [0] * 6)
    with pytest.raises(DatagramError, match='6 values'):
        wire.encode_load_cell(1, 0.0, [0] * 5)
    assert issubclass(DatagramError, ValueError)


def test_sequence_tracker_counts():
    tr = wire.SequenceTracker(reset_window=100)
    results = [tr.update(s) for s in (10, 11, 11, 14, 12, 15, 2 ** 32 - 200)]
    assert results == ['first', 'next', 'duplicate', 'gap', 'old', 'next', 'restart']
    assert ((tr.received, tr.lost, tr.gaps, tr.duplicates, tr.out_of_order, tr.restarts)
            == (5, 2, 1, 1, 1, 1))
    wrap = wire.SequenceTracker()
    assert ([wrap.update(s) for s in (2 ** 32 - 2, 2 ** 32 - 1, 0, 1)]
            == ['first', 'next', 'next', 'next'])
    assert wire.next_sequence(2 ** 32 - 1) == 0


DECODERS = (wire.decode, wire.decode_load_cell, wire.decode_setpoint, wire.decode_feedback)


def _check_any(data):
    for decoder in DECODERS:
        try:
            result = decoder(data)
        except DatagramError:
            continue
        assert result.encode() == bytes(data)   # what decodes, re-encodes to the same bytes


@settings(max_examples=2500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=120))
def test_arbitrary_bytes_decode_or_raise_datagram_error(data):
    _check_any(data)


@settings(max_examples=2500, deadline=None)
@given(st.sampled_from([b'LCEL', b'HXSP', b'HXFB']), st.integers(0, 3),
       st.binary(min_size=0, max_size=60))
def test_valid_headers_with_arbitrary_bodies(magic, version, body):
    # the interesting case: right magic and (mostly) right version, arbitrary payload/size
    _check_any(magic + version.to_bytes(2, 'little') + body)
