"""The test broker itself (tests/broker.py): a real Mosquitto that QoS 1 messages cross,
that a kill -9 stops at once, and that comes back on the same port."""

from __future__ import annotations

import socket
import threading

import paho.mqtt.client as mqtt
from broker import Mosquitto
from paho.mqtt.enums import CallbackAPIVersion


def _client(broker: Mosquitto, name: str) -> mqtt.Client:
    c = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=name, protocol=mqtt.MQTTv5)
    c.connect("127.0.0.1", broker.port)
    return c


def test_a_qos1_message_crosses_the_broker(mosquitto: Mosquitto) -> None:
    got: list[bytes] = []
    done = threading.Event()
    sub = _client(mosquitto, "sub")

    def on_message(client: mqtt.Client, userdata: object, msg: mqtt.MQTTMessage) -> None:
        got.append(bytes(msg.payload))
        done.set()

    sub.on_message = on_message
    sub.loop_start()
    try:
        sub.subscribe("t/#", qos=1)[0]
        pub = _client(mosquitto, "pub")
        pub.loop_start()
        try:
            # The subscription may not be in place yet: publish until it is.
            for _ in range(50):
                pub.publish("t/x", b"hello", qos=1).wait_for_publish(5)
                if done.wait(0.1):
                    break
        finally:
            pub.loop_stop()
            pub.disconnect()
    finally:
        sub.loop_stop()
        sub.disconnect()
    assert got
    assert got[0] == b"hello"


def test_kill_stops_it_and_start_brings_it_back_on_the_same_port(mosquitto: Mosquitto) -> None:
    port = mosquitto.port
    mosquitto.kill()
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0
    mosquitto.start()
    assert mosquitto.port == port
    socket.create_connection(("127.0.0.1", port), timeout=2).close()
