"""A TCP proxy that can black-hole a link, for radio dropouts in the fleet tests.

A bot's radio link to the hub drops out for minutes without closing anything:
the TCP connection stays open and bytes go nowhere. :class:`DropoutProxy`
sits between a client (the bot's MQTT client) and a server (the broker) on
loopback and forwards both ways; :meth:`DropoutProxy.blackhole` then swallows
every byte in both directions while keeping every connection open, and
accepts new connections but black-holes them too (a reconnect during a
dropout reaches nothing). :meth:`DropoutProxy.restore` forwards again: the
connections made during the dropout, and those still open from before,
carry traffic again, as after a real radio fade (whatever was swallowed is
gone, as on a real link whose retransmissions timed out).

One thread, one selector; each direction's pending bytes are bounded
(:data:`MAX_PENDING`): a side that does not read stops the other from being read.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading
from dataclasses import dataclass, field

__all__ = ["DropoutProxy"]

#: Bytes one direction holds at most before the proxy stops reading its source.
MAX_PENDING = 1 << 20
_CHUNK = 65536


@dataclass
class _Pipe:
    client: socket.socket
    server: socket.socket
    to_server: bytearray = field(default_factory=bytearray)
    to_client: bytearray = field(default_factory=bytearray)


class DropoutProxy:
    """Forward ``127.0.0.1:port`` → ``upstream``; black-hole it on demand.

    Attributes:
        port: where clients connect.
        swallowed: bytes dropped by black-holes so far (both directions).
    """

    def __init__(self, upstream_port: int, upstream_host: str = "127.0.0.1") -> None:
        self.upstream = (upstream_host, upstream_port)
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.setblocking(False)
        self.port: int = self._listener.getsockname()[1]
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._listener, selectors.EVENT_READ, None)
        self._pipes: dict[socket.socket, _Pipe] = {}
        self._black = False
        self.swallowed = 0
        self._stop = False
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="dropout-proxy", daemon=True)

    # ------------------------------------------------------------------ control

    def start(self) -> DropoutProxy:
        self._thread.start()
        return self

    def blackhole(self) -> None:
        """From now on every byte either way is dropped; connections stay open."""
        self._black = True
        self._wake()

    def restore(self) -> None:
        """Forward again."""
        self._black = False
        self._wake()

    def cut(self) -> None:
        """Close every connection (a link that fails loudly, not a fade)."""
        self._call("cut")

    def close(self) -> None:
        self._stop = True
        self._wake()
        self._thread.join(5)
        if self._error is not None:
            raise RuntimeError("the proxy thread failed") from self._error

    def __enter__(self) -> DropoutProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ thread

    _pending_call: str | None = None

    def _call(self, what: str) -> None:
        self._pending_call = what
        self._wake()

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            self._wake_w.send(b"\0")

    def _main(self) -> None:
        try:
            while not self._stop:
                self._rearm()
                for key, _ in self._sel.select(0.5):
                    if key.data == "wake":
                        with contextlib.suppress(BlockingIOError):
                            self._wake_r.recv(4096)
                        if self._pending_call == "cut":
                            self._pending_call = None
                            for pipe in list({id(p): p for p in self._pipes.values()}.values()):
                                self._drop(pipe)
                    elif key.data is None:
                        self._accept()
                    else:
                        self._service(key.fileobj)  # type: ignore[arg-type]
        except BaseException as exc:
            self._error = exc
        finally:
            for pipe in list({id(p): p for p in self._pipes.values()}.values()):
                self._drop(pipe)
            self._sel.close()
            self._listener.close()
            self._wake_r.close()
            self._wake_w.close()

    def _accept(self) -> None:
        try:
            client, _ = self._listener.accept()
        except BlockingIOError:
            return
        try:
            server = socket.create_connection(self.upstream, timeout=5)
        except OSError:
            client.close()
            return
        for s in (client, server):
            s.setblocking(False)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        pipe = _Pipe(client, server)
        self._pipes[client] = pipe
        self._pipes[server] = pipe
        self._sel.register(client, selectors.EVENT_READ, "sock")
        self._sel.register(server, selectors.EVENT_READ, "sock")

    def _rearm(self) -> None:
        for sock, pipe in list(self._pipes.items()):
            outgoing = pipe.to_server if sock is pipe.server else pipe.to_client
            incoming_room = pipe.to_client if sock is pipe.server else pipe.to_server
            events = 0
            if len(incoming_room) < MAX_PENDING:
                events |= selectors.EVENT_READ
            if outgoing:
                events |= selectors.EVENT_WRITE
            with contextlib.suppress(KeyError, ValueError):
                if events:
                    self._sel.modify(sock, events, "sock")
                else:
                    self._sel.modify(sock, selectors.EVENT_READ, "sock")

    def _service(self, sock: socket.socket) -> None:
        pipe = self._pipes.get(sock)
        if pipe is None:
            return
        from_client = sock is pipe.client
        buffer = pipe.to_server if from_client else pipe.to_client
        outgoing = pipe.to_client if from_client else pipe.to_server
        # Write what waits for this socket first.
        if outgoing:
            try:
                sent = sock.send(outgoing)
                del outgoing[:sent]
            except BlockingIOError:
                pass
            except OSError:
                self._drop(pipe)
                return
        if len(buffer) >= MAX_PENDING:
            return
        try:
            data = sock.recv(_CHUNK)
        except BlockingIOError:
            return
        except OSError:
            self._drop(pipe)
            return
        if not data:
            self._drop(pipe)
            return
        if self._black:
            self.swallowed += len(data)
            return
        buffer += data
        other = pipe.server if from_client else pipe.client
        try:
            sent = other.send(buffer)
            del buffer[:sent]
        except BlockingIOError:
            pass
        except OSError:
            self._drop(pipe)

    def _drop(self, pipe: _Pipe) -> None:
        for s in (pipe.client, pipe.server):
            self._pipes.pop(s, None)
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(s)
            with contextlib.suppress(OSError):
                s.close()
