"""The ``[fleet]`` table: who this bot is, where its records go, and the outbox.

::

    [fleet]
    bot_id = 3                   # the bot's number (>= 0); unset: records carry "bot": null
    publish = "mqtt://hub:1883"  # the broker to publish to (port default 1883); unset: none
    outbox = "/var/lib/jaiabot-sensors/outbox"   # unset: $XDG_STATE_HOME/jaiabot-sensors/outbox
    outbox_max_mb = 512          # payload bytes the outbox holds before the oldest go
    outbox_sync = "normal"       # "normal": a commit survives kill -9; "full": power loss too
    health_every = 5.0           # s between published health snapshots
    resend_after = 30.0          # s after which an unacknowledged record is sent again
    status_every = 5.0           # s between the bot's retained status messages

The command line's ``--bot-id``, ``--publish`` and ``--outbox`` override the
file. Publishing needs a bot id (the topics name the bot, specs/fleet.md);
that is checked where both are known, once the command line is merged in.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from jaiabot_sensors.binding import setting

__all__ = ["DEFAULT_MQTT_PORT", "FleetSettings", "default_outbox", "parse_mqtt_url"]

#: The broker's port when a URL names none (MQTT's registered port).
DEFAULT_MQTT_PORT = 1883

_SYNC = ("normal", "full")


def parse_mqtt_url(url: str) -> tuple[str, int]:
    """The (host, port) of ``mqtt://HOST[:PORT]``.

    Raises:
        ValueError: any other form (another scheme, no host, a path, a query,
            user information, a port outside 1..65535).
    """
    if not isinstance(url, str):
        raise ValueError(f"expected a URL string, got {url!r}")
    form = f"expected mqtt://HOST[:PORT], got {url!r}"
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        raise ValueError(form) from None
    if parts.scheme != "mqtt" or not parts.hostname:
        raise ValueError(form)
    if parts.path not in ("", "/") or parts.query or parts.fragment or "@" in parts.netloc:
        raise ValueError(form)
    if port is None:
        if parts.netloc.endswith(":"):
            raise ValueError(form)
        port = DEFAULT_MQTT_PORT
    if not 1 <= port <= 65535:
        raise ValueError(form)
    return parts.hostname, port


def default_outbox() -> Path:
    """``$XDG_STATE_HOME/jaiabot-sensors/outbox``, or under ``~/.local/state``."""
    state = os.environ.get("XDG_STATE_HOME") or ""
    base = Path(state) if os.path.isabs(state) else Path.home() / ".local" / "state"
    return base / "jaiabot-sensors" / "outbox"


@dataclass(frozen=True, slots=True)
class FleetSettings:
    """The bot's identity and publishing (module docstring).

    Attributes:
        bot_id: the bot's number, in every record's ``bot`` (specs/json.md
            §9) and in its topics; None: records carry ``"bot": null`` and
            nothing is published.
        publish: ``mqtt://HOST[:PORT]`` of the broker; None: no publishing.
        outbox: the outbox's directory; None: :func:`default_outbox`.
        outbox_max_mb: MiB of payload the outbox holds; over it the oldest
            records go, counted.
        outbox_sync: ``"normal"`` or ``"full"`` (SQLite's ``synchronous``).
        health_every: s between health snapshots.
        resend_after: s after which an unacknowledged record is sent again.
        status_every: s between the bot's retained status messages.

    Raises:
        ValueError: a value out of its range, or a ``publish`` that is not
            an ``mqtt://`` URL (the message names the field first).
    """

    bot_id: int | None = setting(
        None, doc="the bot's number, in every record; unset: null", limits=">= 0", example=0
    )
    publish: str | None = setting(
        None,
        doc="the broker; unset: no publishing",
        limits="mqtt://HOST[:PORT]",
        example="mqtt://127.0.0.1",
    )
    outbox: str | None = setting(
        None,
        doc="the outbox directory; unset: in $XDG_STATE_HOME",
        example="/var/lib/jaiabot-sensors",
    )
    outbox_max_mb: int = setting(
        512, doc="payload the outbox holds; over it the oldest go", unit="MiB", limits=">= 1"
    )
    outbox_sync: str = setting(
        "normal", doc='a commit survives kill -9; "full": power loss too', limits="normal or full"
    )
    health_every: float = setting(5.0, doc="between health snapshots", unit="s", limits="> 0")
    resend_after: float = setting(
        30.0, doc="an unacknowledged record is sent again after", unit="s", limits="> 0"
    )
    status_every: float = setting(
        5.0, doc="between the bot's retained status messages", unit="s", limits="> 0"
    )

    def __post_init__(self) -> None:
        if self.bot_id is not None and (isinstance(self.bot_id, bool) or self.bot_id < 0):
            raise ValueError(f"bot_id must be an integer >= 0, got {self.bot_id!r}")
        if self.publish is not None:
            try:
                parse_mqtt_url(self.publish)
            except ValueError as exc:
                raise ValueError(f"publish must be mqtt://HOST[:PORT]: {exc}") from None
        if self.outbox is not None and not self.outbox.strip():
            raise ValueError("outbox must be a directory, got an empty path")
        if isinstance(self.outbox_max_mb, bool) or self.outbox_max_mb < 1:
            raise ValueError(f"outbox_max_mb must be >= 1, got {self.outbox_max_mb!r}")
        if self.outbox_sync not in _SYNC:
            raise ValueError(f"outbox_sync must be normal or full, got {self.outbox_sync!r}")
        for name in ("health_every", "resend_after", "status_every"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v}")

    @property
    def broker(self) -> tuple[str, int] | None:
        """The (host, port) of :attr:`publish`; None when not publishing."""
        return parse_mqtt_url(self.publish) if self.publish is not None else None

    @property
    def outbox_dir(self) -> Path:
        """The outbox's directory: :attr:`outbox`, or :func:`default_outbox`."""
        return Path(self.outbox).expanduser() if self.outbox is not None else default_outbox()
