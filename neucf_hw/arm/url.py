"""Arm URLs: ``kortex://USER:PASSWORD@HOST[:PORT][?option=value&...]``.

Options (all validated; unknown ones are rejected with the expected form):
  udp_port               UDP port for cyclic data (default 10001; 0 disables UDP)
  session_timeout_ms     session inactivity timeout sent to the arm (default 60000)
  connection_timeout_ms  connection inactivity timeout: the arm stops motion after this silence (default 2000)
  rpc_timeout_s          per-call timeout (default 5)
  watchdog_ms            client watchdog: stop the arm when velocity commands stop for this long (default 300)
  retries                reconnection attempts after a lost connection (default 3)
  track_gain_per_s       position streaming (track): velocity per cm of tracking error (default 4 /s)
  accel_limit_cm_s2      command monitor: a velocity stream's change is kept within this Cartesian
                         acceleration (default 50, the arm's; 0 turns the monitor off)
  spin_us                poll for each response this long before sleeping (default 0: off); trades CPU
                         for latency when the peer answers within it (an emulator in another process)
"""
from __future__ import annotations

from dataclasses import dataclass, field
from urllib.parse import parse_qsl, unquote, urlsplit

from ..geometry import CARTESIAN_ACCEL_CM_S2

FORM = "kortex://USER:PASSWORD@HOST[:PORT][?option=value&...]"
DEFAULT_PORT = 10000
DEFAULT_UDP_PORT = 10001


@dataclass(frozen=True)
class ArmOptions:
    udp_port: int = DEFAULT_UDP_PORT
    session_timeout_ms: int = 60000
    connection_timeout_ms: int = 2000
    rpc_timeout_s: float = 5.0
    watchdog_ms: int = 300
    retries: int = 3
    accel_limit_cm_s2: float = CARTESIAN_ACCEL_CM_S2
    track_gain_per_s: float = 4.0
    spin_us: int = 0


_OPTION_TYPES = {"udp_port": int, "session_timeout_ms": int, "connection_timeout_ms": int,
                 "rpc_timeout_s": float, "watchdog_ms": int, "retries": int,
                 "accel_limit_cm_s2": float, "track_gain_per_s": float, "spin_us": int}
_RANGES = {"udp_port": (0, 65535), "session_timeout_ms": (100, 3_600_000), "connection_timeout_ms": (50, 600_000),
           "rpc_timeout_s": (0.01, 600.0), "watchdog_ms": (20, 60_000), "retries": (0, 100),
           "accel_limit_cm_s2": (0.0, 1000.0), "track_gain_per_s": (0.0, 50.0), "spin_us": (0, 10_000)}


@dataclass(frozen=True)
class ArmUrl:
    scheme: str
    host: str
    port: int = DEFAULT_PORT
    username: str = "admin"
    password: str = "admin"
    options: ArmOptions = field(default_factory=ArmOptions)

    def redacted(self) -> str:
        return f"{self.scheme}://{self.username}:***@{self.host}:{self.port}"


def redact_url(url: str) -> str:
    """``url`` with any password replaced by ``***`` (for messages and logs).

    The user information ends at the last ``@``, wherever it is: a password holding ``/``, ``?``,
    ``#`` or ``@`` unencoded (a URL parser then reads part of it as path or query) stays hidden too."""
    if not isinstance(url, str):
        return repr(url)
    head, sep, rest = url.partition("://")
    if not sep:
        head, rest = "", url
    at = rest.rfind("@")
    if at < 0:
        return url
    user, colon, _ = rest[:at].partition(":")
    return f"{head}{sep}{user}{':***' if colon else ''}@{rest[at + 1:]}"


def _port_of(parts, shown: str) -> int:
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"arm URL {shown!r} has an invalid port; expected {FORM}") from None
    if port is None:
        return DEFAULT_PORT
    if port == 0:
        raise ValueError(f"arm URL {shown!r} has port 0; give the arm's port (1-65535, the arm's is {DEFAULT_PORT})")
    return port


def parse_arm_url(url: str) -> ArmUrl:
    """Parse and validate an arm URL; every error message shows the URL with its password hidden."""
    if not isinstance(url, str) or "://" not in url:
        raise ValueError(f"arm URL {redact_url(url)!r} is not of the form {FORM}")
    parts = urlsplit(url)
    shown = redact_url(url)
    if not parts.scheme:
        raise ValueError(f"arm URL {shown!r} has no scheme; expected {FORM}")
    if "@" in url.partition("://")[2] and "@" not in parts.netloc:
        raise ValueError(f"arm URL {shown!r}: its user or password holds '/', '?' or '#'; write them "
                         f"percent-encoded (%2F, %3F, %23)")
    host = parts.hostname
    if not host:
        raise ValueError(f"arm URL {shown!r} has no host; expected {FORM}")
    port = _port_of(parts, shown)
    if parts.path not in ("", "/"):
        raise ValueError(f"arm URL {shown!r} has a path {parts.path!r}; expected {FORM}")
    username = unquote(parts.username) if parts.username else "admin"
    password = unquote(parts.password) if parts.password is not None else "admin"
    values = {}
    for key, raw in parse_qsl(parts.query, keep_blank_values=True, strict_parsing=False):
        if key not in _OPTION_TYPES:
            raise ValueError(f"unknown option {key!r} in arm URL; known options: {', '.join(sorted(_OPTION_TYPES))} "
                             f"(form: {FORM})")
        if key in values:
            raise ValueError(f"option {key!r} is given twice in the arm URL")
        try:
            value = _OPTION_TYPES[key](raw)
        except ValueError:
            raise ValueError(f"option {key}={raw!r} in arm URL is not a valid {_OPTION_TYPES[key].__name__}") from None
        lo, hi = _RANGES[key]
        if not lo <= value <= hi:
            raise ValueError(f"option {key}={raw} in arm URL is outside [{lo}, {hi}]")
        values[key] = value
    return ArmUrl(parts.scheme, host, port, username, password, ArmOptions(**values))
