"""The live view fits an 80-column terminal: nothing cut (no ellipsis), every header and its legend shown."""

from __future__ import annotations

import io
import math
from pathlib import Path
from types import SimpleNamespace

from rich.console import Console

from mavplan.fly.live import COLUMNS, LEGEND, fleet_table


class _Watch:
    margin_m_s = 3.3
    exceeded = True

    def current(self):
        return SimpleNamespace(speed_m_s=12.3)


class _Clock:
    def __init__(self, t0: dict[str, float]):
        self.t0_boot = t0

    def plan_time(self, v):
        return -999.0 if v.name == "uav10" else 1234.5


def _vehicle(name: str, state: str, mode: str, silent: float):
    telemetry = SimpleNamespace(seq=123, mode=mode, airspeed=21.46)
    return SimpleNamespace(name=name, state=state, telemetry=telemetry, commanded_airspeed=22.04,
                           plan=SimpleNamespace(horizon_s=1800.0), silent_for_s=lambda: silent)


def _worst_flight():
    """The widest cells a flight shows: long states and modes, big numbers, a silent link."""
    vehicles = [_vehicle("uav1", "waiting release", "LOITER", 0.2),
                _vehicle("uav10", "not launched (disarmed)", "TAKEOFF", 12.3),
                _vehicle("uav3", "abort failed: LOITER", "MANUAL", math.inf)]
    keeper = SimpleNamespace(state=SimpleNamespace(clock_error_m=1234.0, clock_error_s=-12.3, cross_track_m=123.0))
    return SimpleNamespace(
        fleet=SimpleNamespace(source=Path("/tmp/out/mission10min/solution.json"), horizon_s=1800.0), phase="synchronized start",
        vehicles=vehicles, keepers={v.name: keeper for v in vehicles}, nearest={"uav1": 12345.0, "uav10": 40.0},
        clock=_Clock({"uav1": 0.0, "uav10": 0.0}), winds={v.name: _Watch() for v in vehicles},
    )


def _render(width: int) -> str:
    out = io.StringIO()
    Console(file=out, width=width, force_terminal=False, color_system=None).print(fleet_table(_worst_flight()))
    return out.getvalue()


def test_the_live_view_renders_within_80_columns_without_cutting_anything():
    text = _render(80)
    lines = text.splitlines()
    assert max(len(ln) for ln in lines) <= 80, text
    assert "…" not in text and "..." not in text, text
    header = next(ln for ln in lines if ln.lstrip().startswith("uav "))
    assert all(h in header for h, _ in COLUMNS), header  # every header whole, on one line
    for cell in ("uav10", "1234", "-12.3", "123", "22/21", "12.3/3.3!", "12345", "12s", "never", "1234",
                 "-999", "LOITER", "TAKEOFF", "T 1800 s"):
        assert cell in text, (cell, text)
    legend = " ".join(text.split())
    assert " ".join(LEGEND.split()) in legend  # the legend, wrapped at the table's width


def test_every_short_header_is_explained_in_the_legend():
    for header, _ in COLUMNS[3:]:
        assert header.split()[0] + ":" in LEGEND, header
