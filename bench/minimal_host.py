"""The least a host can do with the board's stream: the yardstick of bench/cpu_table.py.

    python bench/minimal_host.py PTY

Opens the pty raw, blocks in ``os.read``, splits what arrives on 0x00,
COBS-decodes each frame, checks its CRC32 (big-endian, §2.2), parses the
``SensorData`` and prints it as one JSON line (every field that is set, by
name, from ``ListFields``: ``json_format.MessageToDict`` would cost this
host about half again as much CPU), flushing once per read. No engine, no
discovery, no cfgs, no reconnect, no thread: the board must already be
streaming (cpu_table.py primes it with a ``SensorLink`` first). Exits when
the port hangs up or stdin closes.

Bounded like everything else: a run of more than 4 KiB without a 0x00 is
thrown away.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import tty
import zlib

from cobs import cobs
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import DecodeError, Message

from jaiabot_sensors.messages import SensorData

_MAX_PENDING = 4096


def as_dict(msg: Message) -> dict[str, object]:
    """The fields of ``msg`` that are set, nested messages as dicts."""
    out: dict[str, object] = {}
    for field, value in msg.ListFields():
        if field.type != FieldDescriptor.TYPE_MESSAGE:
            out[field.name] = list(value) if field.is_repeated else value
        elif field.is_repeated:
            out[field.name] = [as_dict(v) for v in value]
        else:
            out[field.name] = as_dict(value)
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    fd = os.open(args[0], os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    # The benchmark ends the run by closing stdin.
    threading.Thread(target=lambda: (sys.stdin.read(), os._exit(0)), daemon=True).start()
    out = sys.stdout
    pending = b""
    while True:
        try:
            data = os.read(fd, 4096)
        except OSError:
            return 0
        if not data:
            return 0
        *frames, pending = (pending + data).split(b"\x00")
        if len(pending) > _MAX_PENDING:
            pending = b""
        lines = []
        for raw in frames:
            try:
                body = cobs.decode(raw)
            except cobs.DecodeError:
                continue
            if len(body) < 5 or zlib.crc32(body[:-4]) != int.from_bytes(body[-4:], "big"):
                continue
            msg = SensorData()
            try:
                msg.ParseFromString(body[:-4])
            except DecodeError:
                continue
            lines.append(json.dumps(as_dict(msg), separators=(",", ":"), default=repr) + "\n")
        if lines:
            out.write("".join(lines))
            out.flush()


if __name__ == "__main__":
    sys.exit(main())
