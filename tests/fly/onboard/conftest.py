"""A scripted ArduPlane for the applet under lupa: the fake scripting API (mock_vehicle.lua) bound to a test's state."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from mavplan.fly.onboard import APPLET, TABLE_NAME
from mavplan.fly.onboard.table import t0_parameters, table_text
from mavplan.geodesy import enu_to_geodetic
from mavplan.link.mock_vehicle.lua import ScriptRunner, gps_week_ms_of_unix

#: The fake vehicle's Unix time at boot (any instant: GPS week 2347)
UNIX_AT_BOOT = 1_767_000_000.0


@dataclass
class FakeHost:
    """The vehicle a test moves by hand: boot ms, ENU position (the plan's origin), speeds, mission item, links."""

    origin: object
    files: dict[str, str]
    now_ms: int = 0
    enu: np.ndarray | None = None
    vel_enu: np.ndarray = field(default_factory=lambda: np.zeros(3))
    air: float | None = 20.0
    wind_ne: tuple[float, float] = (0.0, 0.0)
    nav: int = 0
    mission_len: int = 40
    gcs_seen_ms: int = 0
    params: dict[str, float] = field(default_factory=lambda: {"AIRSPEED_MIN": 10.0, "AIRSPEED_MAX": 30.0})
    texts: list[str] = field(default_factory=list)
    named: dict[str, list[tuple[int, float]]] = field(default_factory=dict)
    commands: list[tuple[int, float, float]] = field(default_factory=list)  # (ms, command, speed)
    set_currents: list[tuple[int, int]] = field(default_factory=list)  # (ms, seq)

    def millis(self):
        return self.now_ms

    def gps_time(self):
        week, ms = gps_week_ms_of_unix(UNIX_AT_BOOT + self.now_ms / 1000.0)
        return week, ms, self.now_ms

    def location(self):
        if self.enu is None:
            return None
        lat, lon, h = enu_to_geodetic(*(float(x) for x in self.enu), self.origin)
        return int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), int(round((self.origin.height_m + self.enu[2]) * 100))

    def velocity_ned(self):
        return float(self.vel_enu[1]), float(self.vel_enu[0]), -float(self.vel_enu[2])

    def wind_ned(self):
        return self.wind_ne[1], self.wind_ne[0], 0.0

    def airspeed(self):
        return self.air

    def nav_index(self):
        return self.nav

    def set_current(self, seq):
        if not 1 <= seq < self.mission_len:
            return False
        self.set_currents.append((self.now_ms, int(seq)))
        self.nav = int(seq)
        return True

    def run_command_int(self, command, p1, p2, p3, p4):
        self.commands.append((self.now_ms, int(command), float(p2)))
        return 0

    def gcs_last_seen_ms(self):
        return self.gcs_seen_ms

    def send_text(self, severity, text):
        self.texts.append(str(text))

    def send_named_float(self, name, value):
        self.named.setdefault(str(name), []).append((self.now_ms, float(value)))

    def add_param(self, name, default):
        self.params.setdefault(str(name), float(default))
        return True

    def get_param(self, name):
        return self.params.get(str(name))

    def set_param(self, name, value):
        self.params[str(name)] = float(value)
        return True

    def read_file(self, path):
        return self.files.get(str(path))

    # -- test helpers

    def boot_of_plan_time(self, t0_boot_s: float) -> dict[str, float]:
        """MVP_T0_* putting t0 at boot second ``t0_boot_s``."""
        return t0_parameters(UNIX_AT_BOOT + t0_boot_s)


class Applet:
    """The applet running on a FakeHost: ``run_until(ms)`` steps the clock in 10 ms ticks."""

    def __init__(self, host: FakeHost):
        self.host = host
        self.runner = ScriptRunner(APPLET.read_text(encoding="utf-8"), host, name=APPLET.name)
        self.runner.step()  # the chunk: creates the parameters, returns the update function
        assert self.runner.error is None, self.runner.error

    @property
    def M(self):
        return self.runner.export

    def tick(self, ms: int = 100) -> None:
        self.host.now_ms += ms
        self.runner.step()
        assert self.runner.error is None, self.runner.error
        assert not [t for t in self.host.texts if "MVP: error" in t], self.host.texts


@pytest.fixture
def make_applet(fleet):
    def make(uav_index: int = 0, *, table: str | None = None, **params) -> Applet:
        u = fleet.uavs[uav_index]
        files = {f"scripts/{TABLE_NAME}": table if table is not None else table_text(fleet, u)}
        host = FakeHost(origin=fleet.origin, files=files)
        a = Applet(host)
        host.params.update({f"MVP_{k}": float(v) for k, v in params.items()})
        return a

    return make
