"""The campaign's link relays (sitl_tests/campaign/relay.py) pass every byte both ways, in order, over loopback."""

from __future__ import annotations

import socket
import threading

import pytest

from sitl_tests.campaign.relay import TcpRelay, UdpRelay


def _recv_exactly(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            break
        data += chunk
    return data


@pytest.mark.timeout(30)
def test_tcp_relay_carries_both_ways_in_order_after_a_late_connect():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    got: list[socket.socket] = []
    threading.Thread(target=lambda: got.append(server.accept()[0]), daemon=True).start()
    relay = TcpRelay(server.getsockname()[1], delay_s=0.02, connect_after_s=0.3)
    try:
        client = socket.create_connection(("127.0.0.1", relay.port), timeout=10)
        client.settimeout(10)
        payload = b"".join(bytes([i % 256]) * 50 for i in range(200))  # 10 kB, distinguishable order
        client.sendall(payload)
        for _ in range(100):
            if got:
                break
            threading.Event().wait(0.1)
        assert got, "the relay never connected upstream"
        upstream = got[0]
        upstream.settimeout(10)
        assert _recv_exactly(upstream, len(payload)) == payload
        upstream.sendall(b"reply" * 100)
        assert _recv_exactly(client, 500) == b"reply" * 100
        assert relay.connected_at is not None
        client.close()
        upstream.close()
    finally:
        relay.close()
        server.close()


@pytest.mark.timeout(30)
def test_udp_relay_passes_the_vehicle_link_to_the_listener_and_answers_back_to_the_vehicle():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    vehicle_port = probe.getsockname()[1]  # where the "vehicle" sends (PX4: 14540+N)
    probe.close()
    relay = UdpRelay(vehicle_port, delay_s=0.01)
    fly = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fly.bind(("127.0.0.1", relay.port))  # mavplan fly's udpin
    fly.settimeout(10)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(10)
    try:
        for i in range(20):
            vehicle.sendto(f"msg{i}".encode(), ("127.0.0.1", vehicle_port))
        received = []
        for _ in range(20):
            data, back = fly.recvfrom(100)
            received.append(data.decode())
        assert received == [f"msg{i}" for i in range(20)]
        fly.sendto(b"command", back)
        data, source = vehicle.recvfrom(100)
        assert data == b"command" and source == ("127.0.0.1", vehicle_port)
    finally:
        relay.close()
        fly.close()
        vehicle.close()
