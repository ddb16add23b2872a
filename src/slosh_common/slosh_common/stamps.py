"""Conversion between float seconds and builtin_interfaces/Time."""
import math

from builtin_interfaces.msg import Time

MAX_STAMP = 2.0 ** 31     # builtin_interfaces/Time.sec is int32


def stamp_ok(seconds):
    """True if ``seconds`` can be a builtin_interfaces/Time (finite, 0 <= t < 2^31)."""
    return math.isfinite(seconds) and 0.0 <= seconds < MAX_STAMP


def to_time(seconds):
    """float seconds -> builtin_interfaces/Time (caller checked stamp_ok)."""
    sec = math.floor(seconds)
    nanosec = int(round((seconds - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=nanosec)


def to_seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9
