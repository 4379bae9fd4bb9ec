"""Hourly weather from the Open-Meteo APIs, through ``openmeteo-requests`` (flatbuffers) on a
``requests-cache`` session with ``retry-requests``, as Open-Meteo's README recommends.

Paper, "ADS-B-Derived Real-World Dataset": the hourly weather of every ADS-B record comes from
Open-Meteo (temperature, relative humidity, precipitation, rain, cloud cover, visibility).

Two APIs, because neither alone has everything:

* the **historical forecast** API (``historical-forecast-api.open-meteo.com/v1/forecast``):
  the archived high-resolution forecasts, the only historical source with ``visibility``, the
  paper's strongest weather effect; first choice for every variable;
* the **archive** API (``archive-api.open-meteo.com/v1/archive``, ERA5 reanalysis, no
  visibility): asked only for the hours and variables the first left empty (NaN), e.g. dates
  before the historical forecasts' coverage (or a 400 "out of allowed range" for the whole
  request, then everything but visibility comes from the archive). Each row's ``source`` says
  which API gave its values.

Failures are one :class:`WeatherFetchError` naming the API's URL, the day range and the cause.
Retries (what ``retry_requests.retry`` does, and what we set deliberately):

* ``retry()`` mounts a urllib3 ``Retry(total=read=connect=retries, backoff_factor,
  status_forcelist, allowed_methods=None)``: connection errors, read timeouts and the listed
  statuses are retried with exponential backoff (0, 0.4, 0.8, 1.6, 3.2 s for the README's 5 and
  0.2). Its default list is (500, 502, 504); we add 503. When they run out: an error.
* 429 (Open-Meteo's minutely/hourly/daily request limits) is NOT left to urllib3: with its
  default ``respect_retry_after_header=True`` it would retry a 429 that has a Retry-After by
  sleeping that long (clamped only at 6 h). We pass ``respect_retry_after_header=False`` and
  handle 429 here: a Retry-After of at most ``max_retry_after_s`` (60 s) is slept and the
  request repeated, at most ``rate_limit_retries`` (2) times; a longer one, none, or the last
  one fails at once with Open-Meteo's reason (a daily limit will not clear by waiting).
* Only complete 200 answers are cached (``allowable_codes=(200,)`` and a filter that checks the
  length-prefixed framing): errors, in-stream errors and truncated bodies are never cached.

The API key (customer API; give the ``customer-`` URLs with it) is sent as the ``X-API-Key``
header (Open-Meteo accepts it there since 2026-04, open-meteo/open-meteo#1438), never as the
``apikey`` query parameter, so it is in no URL: not in urllib3's or requests-cache's log lines,
not in exceptions; requests-cache leaves the header out of its key and stores it as REDACTED.
Messages are scrubbed of it besides.
"""

from __future__ import annotations

import logging
import re
import socket
import time
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd
import requests
from openmeteo_sdk.Variable import Variable
from openmeteo_sdk.WeatherApiResponse import WeatherApiResponse
from retry_requests import retry

from dalek_assets.weather.hourly import (
    WEATHER_COLUMNS,
    HourlyDay,
    hourly_for_day,
    utc_dates_for_day,
)

__all__ = [
    "ARCHIVE_URL",
    "ARCHIVE_VARIABLES",
    "API_KEY_HEADER",
    "HISTORICAL_FORECAST_URL",
    "RETRY_STATUS",
    "WeatherFetchError",
    "fetch_day",
    "fetch_hourly",
    "open_meteo_session",
]

log = logging.getLogger(__name__)

HISTORICAL_FORECAST_URL = "https://historical-forecast-api.open-meteo.com/v1/forecast"
ARCHIVE_URL = "https://archive-api.open-meteo.com/v1/archive"
ARCHIVE_VARIABLES = tuple(v for v in WEATHER_COLUMNS if v != "visibility")  # ERA5 has none
RETRY_STATUS = (500, 502, 503, 504)
# Spelled as in requests-cache's list of auth headers: it redacts them case-sensitively.
API_KEY_HEADER = "X-API-Key"
DEFAULT_EXPIRE = timedelta(days=1)
# Variable of each column in the flatbuffers answer: (openmeteo_sdk Variable, altitude in m).
_SDK = {
    "temperature_2m": (Variable.temperature, 2),
    "relative_humidity_2m": (Variable.relative_humidity, 2),
    "precipitation": (Variable.precipitation, 0),
    "rain": (Variable.rain, 0),
    "cloud_cover": (Variable.cloud_cover, 0),
    "visibility": (Variable.visibility, 0),
}
_RANGE = re.compile(r"out of allowed range", re.IGNORECASE)


class WeatherFetchError(RuntimeError):
    """Open-Meteo gave no usable answer; the message names the URL (no key), days and cause."""


def framing_problem(data: bytes | None) -> str | None:
    """What is wrong with a length-prefixed flatbuffers body (None if its framing is whole):
    each message is a 4-byte little-endian length and that many bytes; Open-Meteo reports an
    error met while streaming as text starting with "Unexpected"."""
    if not data:
        return "empty body"
    pos = n = 0
    while pos < len(data):
        if data[pos:pos + 4] == b"Unex":
            text = data[pos:pos + 200].decode("utf-8", "replace")
            return f"in-stream error: {text!r}"
        if len(data) - pos < 8:
            return f"{len(data) - pos} stray bytes after message {n}"
        length = int.from_bytes(data[pos:pos + 4], "little")
        if pos + 4 + length > len(data):
            return (f"truncated: message {n} declares {length} bytes, "
                    f"{len(data) - pos - 4} present")
        pos += 4 + length
        n += 1
    return None


def body_problem(data: bytes | None) -> str | None:
    """:func:`framing_problem`, then whether each message reads as a ``WeatherApiResponse``
    whose hourly block has whole hours and one value per hour in every variable."""
    problem = framing_problem(data)
    if problem:
        return problem
    pos = 0
    try:
        while pos < len(data):
            length = int.from_bytes(data[pos:pos + 4], "little")
            hourly = WeatherApiResponse.GetRootAs(data, pos + 4).Hourly()
            if hourly is not None:
                t0, t1, step = hourly.Time(), hourly.TimeEnd(), hourly.Interval()
                n = (t1 - t0) // step if step > 0 else -1
                for i in range(hourly.VariablesLength()):
                    if hourly.Variables(i).ValuesLength() != n:
                        return f"variable {i}: {hourly.Variables(i).ValuesLength()} values " \
                               f"for {n} times"
            pos += 4 + length
    except Exception as exc:  # flatbuffers readers raise struct.error, IndexError, ...
        return f"unreadable WeatherApiResponse: {type(exc).__name__}: {exc}"
    return None


def _cacheable(response) -> bool:
    return response.status_code == 200 and body_problem(response.content) is None


def open_meteo_session(cache_path=None, expire_after=DEFAULT_EXPIRE, retries: int = 5,
                       backoff_factor: float = 0.2):
    """Open-Meteo's recommended session: ``requests_cache.CachedSession`` (SQLite at
    ``cache_path``, in memory when None) wrapped by ``retry_requests.retry(retries,
    backoff_factor)``. ``expire_after`` defaults to a day (the README suggests an hour): past
    hours change only when the providers reprocess, and the pipeline asks once a day. See the
    module docstring for what is retried and what is cached."""
    import requests_cache  # lazily, like openmeteo_requests: ~0.4 s each at every run start

    cache = requests_cache.CachedSession(
        str(cache_path) if cache_path is not None else "open-meteo",
        backend="sqlite" if cache_path is not None else "memory",
        expire_after=expire_after,
        allowable_codes=(200,),
        allowable_methods=("GET",),
        filter_fn=_cacheable,
        ignored_parameters=(*requests_cache.DEFAULT_IGNORED_PARAMS, API_KEY_HEADER),
        stale_if_error=False,
    )
    if cache_path is not None:
        Path(cache_path).parent.mkdir(parents=True, exist_ok=True)
    return retry(cache, retries=retries, backoff_factor=backoff_factor,
                 status_to_retry=RETRY_STATUS, respect_retry_after_header=False)


class _Capture:
    """Response hook: the last HTTP response of a request (the client keeps none)."""

    def __init__(self) -> None:
        self.response = None

    def __call__(self, response, *args, **kwargs):
        self.response = response


def _retry_after_s(value) -> float | None:
    if value is None:
        return None
    value = str(value).strip()
    if value.isdigit():
        return float(value)
    try:
        from email.utils import parsedate_to_datetime

        return max(0.0, (parsedate_to_datetime(value) - datetime.now(UTC)).total_seconds())
    except (TypeError, ValueError):
        return None


def _chain(exc: BaseException):
    seen = set()
    stack = [exc]
    while stack:
        e = stack.pop()
        if e is None or id(e) in seen:
            continue
        seen.add(id(e))
        yield e
        stack.extend([e.__cause__, e.__context__, getattr(e, "reason", None)])
        stack.extend(a for a in getattr(e, "args", ()) if isinstance(a, BaseException))


def _cause(exc: BaseException, timeout_s: float, retries: int | None) -> str:
    """A short cause of a failed request, without URLs (no query strings in messages)."""
    chain = list(_chain(exc))
    after = f" after {retries} retries" if retries else ""
    names = {type(e).__name__ for e in chain}
    if any(isinstance(e, requests.exceptions.RetryError) for e in chain):
        m = re.search(r"too many (\d{3}) error responses", " ".join(str(e) for e in chain))
        code = f"HTTP {m.group(1)}" if m else "server errors"
        return f"{code}{after} (bounded retries exhausted)"
    if names & {"ReadTimeoutError", "ReadTimeout", "ConnectTimeoutError", "ConnectTimeout"} or \
            any(isinstance(e, socket.timeout | TimeoutError) for e in chain):
        return f"timed out (timeout {timeout_s:g} s){after}"
    if any(isinstance(e, requests.exceptions.ChunkedEncodingError) for e in chain) or \
            names & {"IncompleteRead", "ProtocolError"}:
        return "connection broken while reading the body (truncated response)"
    if any(isinstance(e, requests.exceptions.ConnectionError) for e in chain):
        return f"connection failed{after}"
    for e in chain:
        if isinstance(e, requests.exceptions.HTTPError) and e.response is not None:
            return f"HTTP {e.response.status_code} {e.response.reason}"
    return f"{type(exc).__name__}"


def _decode(responses, variables: list[str], grid: pd.DatetimeIndex) -> pd.DataFrame:
    """The hourly block of the single answer as ``grid`` rows; ValueError if malformed."""
    if len(responses) != 1:
        raise ValueError(f"{len(responses)} messages for one location")
    hourly = responses[0].Hourly()
    if hourly is None:
        raise ValueError("no hourly block")
    t0, t1, step = hourly.Time(), hourly.TimeEnd(), hourly.Interval()
    if step != 3600 or t1 < t0 or (t1 - t0) % 3600 or t0 % 3600:
        raise ValueError(f"hourly times {t0}..{t1} step {step} are not whole UTC hours")
    n = (t1 - t0) // 3600
    if hourly.VariablesLength() != len(variables):
        raise ValueError(f"{hourly.VariablesLength()} variables for {len(variables)} requested")
    cols = {}
    for i, name in enumerate(variables):
        var = hourly.Variables(i)
        want = _SDK[name]
        got = (var.Variable(), var.Altitude())
        if got != want:
            raise ValueError(f"variable {i} is {got}, requested {name} {want}")
        values = var.ValuesAsNumpy()
        if not isinstance(values, np.ndarray) or values.size != n:
            size = values.size if isinstance(values, np.ndarray) else 0
            raise ValueError(f"{name}: {size} values for {n} hours")
        cols[name] = values.astype(np.float64)
    times = pd.to_datetime(t0 + 3600 * np.arange(n, dtype=np.int64), unit="s", utc=True)
    df = pd.DataFrame(cols, index=pd.DatetimeIndex(times).as_unit("s"))
    if df.index.has_duplicates:
        raise ValueError("repeated hours")
    return df.reindex(grid)


class _OutOfRange(Exception):
    pass


def _fetch_api(client, session, api: str, url: str, latitude: float, longitude: float,
               start: date, end: date, variables: list[str], grid: pd.DatetimeIndex, *,
               api_key: str | None, timeout_s: float, max_retry_after_s: float,
               rate_limit_retries: int, range_fallback: bool = False) -> pd.DataFrame:
    import openmeteo_requests

    params = {
        "latitude": float(latitude), "longitude": float(longitude),
        "start_date": start.isoformat(), "end_date": end.isoformat(),
        "hourly": ",".join(variables), "timezone": "GMT",
    }
    headers = {API_KEY_HEADER: api_key} if api_key else {}
    where = f"Open-Meteo {api} {url} for {start}..{end}"
    adapter = session.get_adapter(url) if hasattr(session, "get_adapter") else None
    retries = getattr(getattr(adapter, "max_retries", None), "total", None)

    def fail(cause: str, exc: BaseException | None = None):
        msg = f"{where} failed: {cause}"
        if api_key:
            msg = msg.replace(api_key, "***")
        raise WeatherFetchError(msg) from (None if exc is None else _Scrubbed(exc, api_key))

    for attempt in range(rate_limit_retries + 1):
        cap = _Capture()
        log.debug("%s: requesting %s", where, params["hourly"])
        try:
            responses = client.weather_api(url, params=params, timeout=timeout_s,
                                           headers=headers, hooks={"response": [cap]})
        except openmeteo_requests.OpenMeteoRequestsError as exc:
            resp = cap.response
            status = getattr(resp, "status_code", None)
            chain = list(_chain(exc))
            if status not in (400, 429) and any(
                    isinstance(e, requests.exceptions.RequestException) for e in chain):
                fail(_cause(exc, timeout_s, retries), exc)  # transport, HTTP status, retries
            if status in (400, 429):
                body = _json_or_none(resp)
                reason = body.get("reason") if isinstance(body, dict) else None
                reason = reason or (resp.text[:200] if resp is not None else "")
                if status == 400 and range_fallback and _RANGE.search(str(reason)):
                    raise _OutOfRange(str(reason)) from None
                if status == 429:
                    wait = _retry_after_s(resp.headers.get("Retry-After"))
                    if wait is not None and wait <= max_retry_after_s \
                            and attempt < rate_limit_retries:
                        log.warning("%s: HTTP 429 (%s); retrying in %.0f s", where, reason, wait)
                        time.sleep(wait)
                        continue
                    ra = "no Retry-After" if wait is None else f"Retry-After {wait:.0f} s"
                    fail(f"HTTP 429 rate limited: {reason} ({ra}; "
                         f"{attempt} rate-limit retries)")
                fail(f"HTTP 400 bad request: {reason}")
            if resp is not None and status == 200:
                inner = chain[-1]
                why = body_problem(resp.content) or f"{type(inner).__name__}: {inner}"
                fail(f"malformed flatbuffers body: {why}", exc)
            fail(_cause(exc, timeout_s, retries), exc)
        problem = body_problem(cap.response.content) if cap.response is not None else None
        if problem:
            _forget(session, cap.response)
            fail(f"malformed flatbuffers body: {problem}")
        try:
            df = _decode(responses, variables, grid)
        except Exception as exc:  # flatbuffers accessors raise struct.error/IndexError/...
            _forget(session, cap.response)
            fail(f"malformed flatbuffers body: {type(exc).__name__}: {exc}", exc)
        if getattr(cap.response, "from_cache", False):
            log.debug("%s: answered from the cache", where)
        return df
    raise AssertionError("unreachable")


def _forget(session, response) -> None:
    """Drop a response that failed to decode from the cache (the cache filter admits only
    well-formed bodies; this covers answers well formed but not what was asked)."""
    key = getattr(response, "cache_key", None)
    cache = getattr(session, "cache", None)
    if key and cache is not None:
        cache.delete(key)


class _Scrubbed(Exception):
    """The original exception's type and text, with the api key removed."""

    def __init__(self, exc: BaseException, api_key: str | None) -> None:
        text = f"{type(exc).__name__}: {exc}"
        super().__init__(text.replace(api_key, "***") if api_key else text)


def _json_or_none(resp):
    try:
        return resp.json() if resp is not None else None
    except ValueError:
        return None


def _as_date(d) -> date:
    if isinstance(d, datetime):
        return d.date()
    return d if isinstance(d, date) else date.fromisoformat(str(d))


def fetch_hourly(latitude: float, longitude: float, start_date, end_date, *, session=None,
                 historical_forecast_url: str = HISTORICAL_FORECAST_URL,
                 archive_url: str = ARCHIVE_URL, api_key: str | None = None,
                 timeout_s: float = 30.0, max_retry_after_s: float = 60.0,
                 rate_limit_retries: int = 2) -> pd.DataFrame:
    """Hourly weather at a point for the UTC dates ``start_date``..``end_date`` (inclusive):
    ``time`` (UTC hour starts, every hour of the range exactly once), :data:`WEATHER_COLUMNS`
    (NaN where no API has a value) and ``source`` ("historical-forecast", "archive",
    "historical-forecast+archive" or "none"). The historical forecast API first (it alone has
    visibility); the archive (ERA5) only for the variables and hours it left NaN. Raises
    :class:`WeatherFetchError`."""
    start, end = _as_date(start_date), _as_date(end_date)
    if end < start:
        raise ValueError(f"end_date {end} before start_date {start}")
    t0 = pd.Timestamp(datetime.combine(start, datetime.min.time(), tzinfo=UTC))
    t1 = pd.Timestamp(datetime.combine(end + timedelta(days=1), datetime.min.time(), tzinfo=UTC))
    grid = pd.date_range(t0, t1, freq="h", inclusive="left").as_unit("s")
    import openmeteo_requests

    session = session if session is not None else open_meteo_session()
    client = openmeteo_requests.Client(session=session)
    common = dict(api_key=api_key, timeout_s=timeout_s, max_retry_after_s=max_retry_after_s,
                  rate_limit_retries=rate_limit_retries)
    try:
        hf = _fetch_api(client, session, "historical-forecast", historical_forecast_url,
                        latitude, longitude, start, end, list(WEATHER_COLUMNS), grid,
                        range_fallback=True, **common)
    except _OutOfRange as exc:
        log.info("historical forecast has no %s..%s (%s); using the archive", start, end, exc)
        hf = pd.DataFrame(np.nan, index=grid, columns=list(WEATHER_COLUMNS))
    from_hf = hf.notna().any(axis=1).to_numpy()
    need = [v for v in ARCHIVE_VARIABLES if hf[v].isna().any()]
    from_ar = np.zeros(len(grid), dtype=bool)
    if need:
        log.info("Open-Meteo archive for %s..%s: %s (empty in the historical forecast)",
                 start, end, ", ".join(f"{v} {int(hf[v].isna().sum())} h" for v in need))
        ar = _fetch_api(client, session, "archive", archive_url, latitude, longitude, start,
                        end, need, grid, **common)
        for v in need:
            fill = hf[v].isna() & ar[v].notna()
            hf.loc[fill, v] = ar.loc[fill, v]
            from_ar |= fill.to_numpy()
    source = np.select([from_hf & from_ar, from_hf, from_ar],
                       ["historical-forecast+archive", "historical-forecast", "archive"],
                       default="none")
    out = hf.reset_index(names="time")
    out["source"] = source
    return out[["time", *WEATHER_COLUMNS, "source"]]


def fetch_day(latitude: float, longitude: float, day: date, tz, **kwargs) -> HourlyDay:
    """The local ``day``'s hourly weather (23/24/25 UTC hours) from Open-Meteo: the UTC dates
    covering it through :func:`fetch_hourly` (same keywords), cut by ``hourly_for_day``."""
    first, last = utc_dates_for_day(day, tz)
    return hourly_for_day(fetch_hourly(latitude, longitude, first, last, **kwargs), day, tz)
