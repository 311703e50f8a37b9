"""Run epochs against day counts done here with datetime, and against published GPS facts."""

import datetime as dt
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imusim.core import timebase as tb

UTC = dt.timezone.utc


def expected_gps(utc, leap):
    """Week and seconds of week from whole days since 1980-01-06 (a Sunday), independently."""
    delta = utc - dt.datetime(1980, 1, 6, tzinfo=UTC)
    us = (delta.days * 86400 + delta.seconds + leap) * 10**6 + delta.microseconds
    week, us_of_week = divmod(us, 604800 * 10**6)
    return week, us_of_week / 1e6, us / 1e6


def test_gps_epoch_is_week_zero():
    assert tb.gps_time("1980-01-06T00:00:00Z") == {
        "week": 0,
        "seconds_of_week": 0.0,
        "gps_seconds": 0.0,
        "leap_seconds": 0,
    }


@pytest.mark.parametrize(
    "utc, leap",
    [("2017-01-01T00:00:00Z", 18), ("2025-06-01T00:00:00Z", 18), ("2003-03-14T15:09:26.5Z", 13)],
)
def test_week_and_seconds_from_day_counts(utc, leap):
    when = tb.parse_start_time(utc)
    week, sow, seconds = expected_gps(when, leap)
    got = tb.gps_time(when)
    assert (got["week"], got["seconds_of_week"], got["gps_seconds"]) == (week, sow, seconds)
    assert got["leap_seconds"] == leap


def test_published_week_numbers():
    # GPS week 1930 began on Sunday 2017-01-01 00:00 GPS, 18 s after midnight UTC.
    assert tb.gps_time("2017-01-01T00:00:00Z")["week"] == 1930
    assert tb.gps_time("2017-01-01T00:00:00Z")["seconds_of_week"] == 18.0
    # The two 10-bit week-number rollovers: week 1024 began 1999-08-22 00:00 GPS (13 leap
    # seconds), week 2048 began 2019-04-07 00:00 GPS (18 leap seconds).
    rollover = tb.gps_time("1999-08-21T23:59:47Z")
    assert (rollover["week"], rollover["seconds_of_week"]) == (1024, 0.0)
    assert rollover["leap_seconds"] == 13
    assert tb.gps_time("2019-04-06T23:59:42Z")["week"] == 2048
    assert tb.gps_time("2019-04-06T23:59:42Z")["seconds_of_week"] == 0.0
    assert tb.gps_time("2019-04-06T23:59:41.5Z")["week"] == 2047
    # TAI - UTC has been 37 s since 2017-01-01 (IERS); TAI - GPS is 19 s.
    assert tb.gps_utc_offset_s("2025-06-01") + tb.TAI_MINUS_GPS_S == 37


@pytest.mark.parametrize(
    "utc, leap",
    [
        ("1981-06-30T23:59:59.999999Z", 0),
        ("1981-07-01T00:00:00Z", 1),
        ("1998-12-31T23:59:59Z", 12),
        ("1999-01-01T00:00:00Z", 13),
        ("2015-06-30T23:59:59Z", 16),
        ("2015-07-01T00:00:00Z", 17),
        ("2016-12-31T23:59:59Z", 17),
        ("2017-01-01T00:00:00Z", 18),
        ("2100-12-31T23:59:59Z", 18),
    ],
)
def test_leap_second_count_at_boundaries(utc, leap):
    assert tb.gps_utc_offset_s(tb.parse_start_time(utc)) == leap


def test_leap_second_table_is_ordered_and_counts_up():
    firsts = [first for first, _ in tb.LEAP_SECONDS]
    assert firsts == sorted(firsts) and len(firsts) == 18
    assert [n for _, n in tb.LEAP_SECONDS] == list(range(1, 19))
    assert all(f.day == 1 and f.month in (1, 7) for f in firsts)


def test_gps_time_steps_over_the_leap_second():
    # 23:59:59 and 00:00:00 UTC are two SI seconds apart: 23:59:60 lies between them.
    before = tb.gps_time("2016-12-31T23:59:59Z")["gps_seconds"]
    after = tb.gps_time("2017-01-01T00:00:00Z")["gps_seconds"]
    assert after - before == 2.0


@pytest.mark.parametrize(
    "text, expected",
    [
        ("2025-06-01T12:30:00Z", dt.datetime(2025, 6, 1, 12, 30, tzinfo=UTC)),
        ("2025-06-01T12:30:00+00:00", dt.datetime(2025, 6, 1, 12, 30, tzinfo=UTC)),
        ("2025-06-01T14:30:00+02:00", dt.datetime(2025, 6, 1, 12, 30, tzinfo=UTC)),
        ("2025-06-01T07:00-0530", dt.datetime(2025, 6, 1, 12, 30, tzinfo=UTC)),
        ("2025-06-01T12:30:00.25Z", dt.datetime(2025, 6, 1, 12, 30, 0, 250000, tzinfo=UTC)),
        ("2025-06-01 12:30:00.123456", dt.datetime(2025, 6, 1, 12, 30, 0, 123456, tzinfo=UTC)),
        ("2025-06-01T12:30:00", dt.datetime(2025, 6, 1, 12, 30, tzinfo=UTC)),  # naive = UTC
        ("2025-06-01", dt.datetime(2025, 6, 1, tzinfo=UTC)),
        ("2025-06-01T00:30:00+01:00", dt.datetime(2025, 5, 31, 23, 30, tzinfo=UTC)),
    ],
)
def test_parse_start_time(text, expected):
    got = tb.parse_start_time(text)
    assert got == expected and got.utcoffset() == dt.timedelta(0)


@pytest.mark.parametrize(
    "bad, words",
    [
        (20250601, "expected a string"),
        (None, "expected a string"),
        ("yesterday", "not an ISO 8601"),
        ("2025-06-01T12:30:00Q", "not an ISO 8601"),
        ("2025-13-01", "month"),
        ("2025-02-30T00:00:00Z", "day"),
        ("2025-06-01T24:00:00Z", "hour"),
        ("2016-12-31T23:59:60Z", "leap second"),
        ("2025-06-01T12:00:00.1234567Z", "6 fractional"),
        ("2025-06-01T12:00:00+25:00", "offset"),
        ("1979-06-01", "1980..2100"),
        ("2101-01-01", "1980..2100"),
        ("1980-01-05T23:59:59Z", "GPS epoch"),
        ("1980-01-06T00:30:00+01:00", "GPS epoch"),
    ],
)
def test_bad_start_times_raise_one_clear_sentence(bad, words):
    with pytest.raises(ValueError) as info:
        tb.parse_start_time(bad)
    message = str(info.value)
    assert words in message and "e.g. '2025-06-01T12:30:00Z'" in message
    assert message.endswith(".") and "\n" not in message


instants = st.datetimes(
    min_value=dt.datetime(1980, 1, 6), max_value=dt.datetime(2100, 12, 31, 23, 59, 59)
).map(lambda d: d.replace(tzinfo=UTC))


@settings(max_examples=200, deadline=None)
@given(when=instants, offset_min=st.integers(-14 * 60, 14 * 60))
def test_parse_format_round_trip(when, offset_min):
    assert tb.parse_start_time(tb.format_utc(when)) == when
    text = tb.format_utc(when)
    assert tb.format_utc(tb.parse_start_time(text)) == text and text.endswith("Z")
    local = when.astimezone(dt.timezone(dt.timedelta(minutes=offset_min)))
    if 1980 <= local.year <= 2100:
        assert tb.parse_start_time(local.isoformat()) == when


@settings(max_examples=100, deadline=None)
@given(when=instants)
def test_gps_time_is_consistent(when):
    got = tb.gps_time(when)
    week, sow, seconds = expected_gps(when, tb.gps_utc_offset_s(when))
    assert (got["week"], got["seconds_of_week"], got["gps_seconds"]) == (week, sow, seconds)
    assert 0.0 <= got["seconds_of_week"] < 604800.0


def test_decimal_year():
    assert tb.decimal_year("2025-01-01") == 2025.0
    assert tb.decimal_year("2025-07-02T12:00:00Z") == 2025 + 182.5 / 365
    assert tb.decimal_year("2028-07-02") == 2028.5  # 183 of the leap year's 366 days
    assert tb.decimal_year("2025-12-31T23:59:59Z") < 2026.0
    # At midnight it is the WMM's day-based decimal year (pygeomag's own implementation).
    pygeomag = pytest.importorskip("pygeomag")
    for day in ("2025-03-01", "2027-11-16", "2028-02-29", "2029-12-31"):
        assert tb.decimal_year(day) == pygeomag.decimal_year_from_date(dt.date.fromisoformat(day))


def test_default_start_is_in_wmm2025():
    assert 2025.0 <= tb.decimal_year(tb.DEFAULT_START) <= 2030.0 - 10 / 365


def test_utc_index_is_exact_over_ten_days_at_1khz():
    start = tb.parse_start_time("2025-06-01T00:00:00.000123Z")
    k = np.arange(0, 864_000_001, 997, dtype=np.int64)  # 1 ms epochs over 10 days, thinned
    t = k / 1000.0
    index = tb.utc_index(t, start)
    assert str(index.dtype) == "datetime64[ns, UTC]"
    ns = index.asi8 - pd.Timestamp(start).value
    assert np.array_equal(ns, k * 1_000_000)  # no drift: exactly t in whole ns
    assert np.array_equal(ns, np.round(t * 1e9).astype(np.int64))
    assert index[-1] == pd.Timestamp(start) + pd.Timedelta(milliseconds=int(k[-1]))
    assert t[-1] > 863_999 and tb.utc_index(864_000.0, start)[0] - index[0] == pd.Timedelta(days=10)
    midnight_ns = 1748736000 * 10**9  # 2025-06-01T00:00:00Z in Unix nanoseconds
    assert tb.utc_index([0.0, 1.5e-9], "2025-06-01").asi8.tolist() == [midnight_ns, midnight_ns + 2]


def test_gps_seconds_follow_the_start():
    t = np.array([0.0, 0.01, 3600.0])
    start_gps = tb.gps_time(tb.DEFAULT_START)["gps_seconds"]
    assert np.array_equal(tb.gps_seconds(t, tb.DEFAULT_START), start_gps + t)


def test_manifest_entry():
    entry = tb.manifest_entry(tb.DEFAULT_START)
    week, sow, seconds = expected_gps(tb.parse_start_time(tb.DEFAULT_START), 18)
    assert entry["start_time_utc"] == "2025-06-01T00:00:00Z"
    assert (entry["gps_week"], entry["gps_seconds_of_week"]) == (week, sow) == (2369, 18.0)
    assert entry["gps_seconds"] == seconds and entry["leap_seconds"] == 18
    assert "UTC = start + t" in entry["time_scale"]
    assert json.loads(json.dumps(entry)) == entry
    naive = tb.manifest_entry(dt.datetime(2025, 6, 1, 12, 0, 0, 500000))
    assert naive["start_time_utc"] == "2025-06-01T12:00:00.500000Z"


def test_module_imports_without_pandas():
    code = (
        "import sys; sys.modules['pandas'] = None; import imusim.core.timebase as t; "
        "t.gps_time(t.{})"
    )
    subprocess.run([sys.executable, "-c", code.format("DEFAULT_START")], check=True)
