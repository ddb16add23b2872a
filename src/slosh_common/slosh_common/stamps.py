"""Conversion between float seconds and builtin_interfaces/Time."""
import math

from builtin_interfaces.msg import Time

MAX_STAMP = 2.0 ** 31     # builtin_interfaces/Time.sec is int32


def stamp_ok(seconds):
    """True if ``seconds`` can be a builtin_interfaces/Time (finite, 0 <= t < 2^31)."""
    return math.isfinite(seconds) and 0.0 <= seconds < MAX_STAMP


def _split(seconds):
    sec = math.floor(seconds)
    nanosec = int(round((seconds - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return int(sec), nanosec


def to_time(seconds):
    """float seconds -> builtin_interfaces/Time (caller checked stamp_ok)."""
    sec, nanosec = _split(seconds)
    return Time(sec=sec, nanosec=nanosec)


def set_time(stamp, seconds):
    """Set a builtin_interfaces/Time in place to float ``seconds``, as ``to_time`` makes it
    (caller checked stamp_ok): no new message in a hot path."""
    stamp.sec, stamp.nanosec = _split(seconds)


def to_seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9
