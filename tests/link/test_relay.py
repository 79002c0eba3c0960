"""The fault relay (mavplan.link.relay) between a ground station and the mock vehicle, on real sockets.

The vehicle is the flying mock (it streams SYSTEM_TIME / GLOBAL_POSITION_INT /
MISSION_CURRENT on its own boot clock at a speed-up); the ground station is a
:class:`~mavplan.link.bus.Link`.  What is asserted is on the vehicle's clock:
no message stamped inside an outage reaches the ground station, a request sent
during an outage is never answered, and the link comes back after it.
"""

from __future__ import annotations

import math
import queue
import subprocess
import sys
import time

import pytest

from mavplan.errors import InputError
from mavplan.link.bus import Link
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig, Transport
from mavplan.link.relay import FaultRelay, Instant, parse_outage

SPEEDUP = 10.0


def test_outage_texts_parse_to_instants_on_the_vehicles_clock():
    o = parse_outage("seq:5+20,+60")
    assert o.start == Instant("seq", 5, 20.0) and o.duration_s == 60.0 and o.end is None
    assert o.window({4: 100.0}, None) is None  # item 5 not reached yet
    assert o.window({4: 100.0, 6: 130.0}, None) == (150.0, 210.0)  # item 6 came first: 5 is past
    to_end = parse_outage("seq:4")
    assert to_end.window({4: 100.0}, None) == (100.0, math.inf)
    rel = parse_outage("release+20,boot:500")
    assert rel.window({5: 200.0}, 5) == (220.0, 500.0)
    assert rel.window({5: 200.0}, None) is None  # no release item given to the relay
    assert parse_outage("boot:12.5-2.5,+1").window({}, None) == (10.0, 11.0)


@pytest.mark.parametrize("text", ["", "seq", "seq:x", "release:3", "boot:10,60", "boot:10,+", "now+3"])
def test_a_bad_outage_text_names_the_option_and_what_is_expected(text):
    with pytest.raises(InputError) as exc:
        parse_outage(text)
    assert "--outage" in exc.value.render() and "FROM[,TO]" in exc.value.render()


def _vehicle(**kw) -> MockVehicleConfig:
    return MockVehicleConfig(sysid=1, fly=True, speedup=SPEEDUP, **kw)


def _boot_stamps(q: queue.Queue, until: float) -> list[tuple[float, str, object]]:
    """(wall, kind, message) of everything the ground station got until the wall instant ``until``."""
    got = []
    while True:
        remaining = until - time.monotonic()
        if remaining <= 0:
            return got
        try:
            msg = q.get(timeout=remaining)
        except queue.Empty:
            return got
        got.append((time.monotonic(), msg.get_type(), msg))


def _wait_boot(q: queue.Queue, boot_s: float, timeout_s: float) -> float:
    """Read ``q`` until a message stamped at or after vehicle time ``boot_s`` arrives; its stamp."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            msg = q.get(timeout=0.5)
        except queue.Empty:
            continue
        stamp = getattr(msg, "time_boot_ms", None)
        if stamp is not None and stamp / 1000.0 >= boot_s:
            return stamp / 1000.0
    raise AssertionError(f"no message stamped after vehicle time {boot_s} s within {timeout_s} s")


def _judge_outage(relay: FaultRelay, q: queue.Queue, link: Link, start_boot: float, end_boot: float) -> None:
    """Through the outage [start_boot, end_boot): nothing stamped inside it arrives, a request sent in it
    is lost both ways, and the vehicle is heard again after it."""
    _wait_boot(q, start_boot - 3.0, 60.0)
    deadline = time.monotonic() + 60.0
    while not relay.silenced:
        assert time.monotonic() < deadline, "the relay never silenced the link"
        time.sleep(0.02)
    link.send("param_request_read", 1, 1, b"AIRSPEED_MAX", -1)  # to the vehicle during the outage
    after = _wait_boot(q, end_boot, 60.0)
    assert after >= end_boot
    assert _boot_stamps(q, time.monotonic() + 1.0), "the vehicle was not heard again after the outage"
    records = relay.records()
    assert len(records) == 1
    rec = records[0]
    assert rec.start_boot_s is not None and rec.end_boot_s is not None
    assert start_boot - 0.5 <= rec.start_boot_s <= start_boot + 1.5
    assert end_boot - 0.5 <= rec.end_boot_s <= end_boot + 1.5
    assert rec.end_wall is not None and rec.end_wall > rec.start_wall
    assert relay.forwarded["dropped"] > 0


def _stamps_seen(q_all: list) -> list[float]:
    return [m.time_boot_ms / 1000.0 for m in q_all if getattr(m, "time_boot_ms", None) is not None]


@pytest.mark.timeout(120)
def test_udp_relay_silences_both_directions_for_its_window_of_vehicle_time():
    with MockFleet([_vehicle()]) as fleet:
        start, end = 40.0, 70.0  # vehicle seconds: 3 s of wall at speed-up 10, from 4 s after boot
        relay = FaultRelay(fleet.urls[0], "udpin:127.0.0.1:0",
                           outages=[parse_outage(f"boot:{start:g},+{end - start:g}")], name="uav1")
        with relay, Link(relay.url) as link:
            q = link.subscribe(1)
            seen = link.subscribe(1)
            _judge_outage(relay, q, link, start, end)
            stamps = _stamps_seen(list(seen.queue))
            replies = [m for m in list(seen.queue) if m.get_type() == "PARAM_VALUE"]
        assert stamps and max(stamps) >= end
        inside = [s for s in stamps if start + 0.5 < s < end - 0.5]
        assert inside == [], f"messages stamped inside the outage reached the ground station: {inside[:5]}"
        assert replies == [], "a request sent during the outage was answered"


@pytest.mark.timeout(120)
def test_tcp_relay_places_an_outage_after_a_mission_item_and_reconnects_nothing():
    """TCP on both sides (ArduPilot SITL's 5760); the outage anchored on item 0 becoming current."""
    with MockFleet([_vehicle(transport=Transport.TCP)]) as fleet:
        relay = FaultRelay(fleet.urls[0], "tcpin:127.0.0.1:0", outages=[parse_outage("seq:0+30,+25")], name="uav1")
        with relay, Link(relay.url) as link:
            q = link.subscribe(1)
            seen = link.subscribe(1)
            deadline = time.monotonic() + 30.0
            while 0 not in relay.clock.seq_boot:
                assert time.monotonic() < deadline, "no MISSION_CURRENT passed the relay"
                time.sleep(0.05)
            anchor = relay.clock.seq_boot[0]
            _judge_outage(relay, q, link, anchor + 30.0, anchor + 55.0)
            stamps = _stamps_seen(list(seen.queue))
        inside = [s for s in stamps if anchor + 30.5 < s < anchor + 54.5]
        assert inside == []
        assert max(stamps) >= anchor + 55.0


@pytest.mark.timeout(60)
def test_the_relays_latency_delays_every_answer_by_at_least_twice_its_delay():
    with MockFleet([_vehicle()]) as fleet, FaultRelay(fleet.urls[0], delay_s=0.4) as relay, Link(relay.url) as link:
        q = link.subscribe(1)
        assert q.get(timeout=20.0) is not None  # the vehicle heard through the relay
        for _ in range(3):
            while not q.empty():
                q.get_nowait()
            sent = time.monotonic()
            link.send("param_request_read", 1, 1, b"AIRSPEED_MIN", -1)
            deadline = sent + 20.0
            while True:
                msg = q.get(timeout=max(0.01, deadline - time.monotonic()))
                if msg.get_type() == "PARAM_VALUE":
                    break
            assert time.monotonic() - sent >= 0.8  # a lower bound: the relay never passes a byte early


@pytest.mark.timeout(120)
def test_mavplan_relay_command_relays_and_reports_its_outages(tmp_path):
    with MockFleet([_vehicle()]) as fleet:
        port = _free_port()
        proc = subprocess.Popen([sys.executable, "-m", "mavplan", "relay", "--vehicle", fleet.urls[0], "--listen",
                                 f"udpin:127.0.0.1:{port}", "--outage", "boot:30,+20", "--name", "uav1",
                                 "--duration", "12", "--json", str(tmp_path / "outages.json")],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        with Link(f"udpout:127.0.0.1:{port}") as link:
            q = link.subscribe(1)
            _wait_boot(q, 55.0, 60.0)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert "uav1: link silenced at vehicle time" in out and "link restored" in out
    import json

    records = json.loads((tmp_path / "outages.json").read_text())["outages"]
    assert len(records) == 1 and 29.0 <= records[0]["start_boot_s"] <= 31.5 and 49.0 <= records[0]["end_boot_s"] <= 51.5


def test_mavplan_relay_refuses_a_bad_url_with_exit_2():
    proc = subprocess.run([sys.executable, "-m", "mavplan", "relay", "--vehicle", "serial:/dev/x", "--listen",
                           "udpin:127.0.0.1:0"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--vehicle" in proc.stderr and "Traceback" not in proc.stderr


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

