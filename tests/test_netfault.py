"""The dropout proxy itself (tests/netfault.py): it forwards, it black-holes both ways
without closing anything, and it forwards again on the same connections."""

from __future__ import annotations

import socket
import threading

from netfault import DropoutProxy


def _echo_server() -> tuple[socket.socket, threading.Thread]:
    server = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        conn, _ = server.accept()
        with conn:
            while data := conn.recv(4096):
                conn.sendall(data)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return server, thread


def _recv(sock: socket.socket, n: int, timeout: float) -> bytes:
    sock.settimeout(timeout)
    data = b""
    try:
        while len(data) < n:
            chunk = sock.recv(n - len(data))
            if not chunk:
                break
            data += chunk
    except TimeoutError:
        pass
    return data


def test_it_forwards_black_holes_both_ways_and_forwards_again() -> None:
    server, thread = _echo_server()
    with server, DropoutProxy(server.getsockname()[1]) as proxy:
        client = socket.create_connection(("127.0.0.1", proxy.port))
        with client:
            client.sendall(b"before")
            assert _recv(client, 6, 5) == b"before"
            proxy.blackhole()
            client.sendall(b"during")
            assert _recv(client, 6, 0.5) == b""  # swallowed, and the socket still open
            assert proxy.swallowed == 6
            proxy.restore()
            client.sendall(b"after")
            assert _recv(client, 5, 5) == b"after"
    thread.join(5)


def test_a_connection_made_during_a_dropout_reaches_nothing_until_it_ends() -> None:
    server, thread = _echo_server()
    with server, DropoutProxy(server.getsockname()[1]) as proxy:
        proxy.blackhole()
        client = socket.create_connection(("127.0.0.1", proxy.port))
        with client:
            client.sendall(b"hello")
            assert _recv(client, 5, 0.5) == b""
            proxy.restore()
            client.sendall(b"again")
            assert _recv(client, 5, 5) == b"again"
    thread.join(5)
