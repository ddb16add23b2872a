"""stamps: float seconds <-> builtin_interfaces/Time; set_time fills a stamp in place as to_time
makes one."""
import pytest

pytest.importorskip('builtin_interfaces')
from builtin_interfaces.msg import Time  # noqa: E402

from slosh_common.stamps import set_time, to_seconds, to_time  # noqa: E402


@pytest.mark.parametrize('seconds, sec, nanosec', [
    (0.0, 0, 0), (15.0025, 15, 2_500_000), (1.9999999996, 2, 0), (27.7625, 27, 762_500_000)])
def test_to_time_and_set_time_agree_with_the_decimal_split(seconds, sec, nanosec):
    assert to_time(seconds) == Time(sec=sec, nanosec=nanosec)
    stamp = Time(sec=99, nanosec=99)
    set_time(stamp, seconds)
    assert stamp == Time(sec=sec, nanosec=nanosec)
    assert to_seconds(stamp) == pytest.approx(seconds, abs=1e-9)
