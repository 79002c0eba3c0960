"""Putting the on-board clock keeper on a vehicle (mavplan.fly.onboard.install) against mock vehicles over MAVLink.

The mocks' MAVFTP server keeps the files; after MAV_CMD_SCRIPTING the mock runs
the uploaded applet under lupa, reading its table from the same filesystem.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mavplan.fly.onboard import APPLET, TABLE_NAME
from mavplan.fly.onboard.install import InstallRefused, install_applet
from mavplan.fly.onboard.table import table_text
from mavplan.link.bus import Link
from mavplan.link.ftp import ardupilot_crc32
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
from mavplan.mission.items import Firmware

SPEEDUP = 10.0
ROOT = Path(__file__).resolve().parents[3]


def _cfg(i: int = 0, **kw) -> MockVehicleConfig:
    kw.setdefault("params", {"SCR_ENABLE": 1.0})
    kw.setdefault("boot_offset_s", 37.0 * i)
    return MockVehicleConfig(sysid=i + 1, fly=True, speedup=SPEEDUP, **kw)


def test_install_puts_verifies_restarts_and_hears_the_applet_ready(fleet):
    u = fleet.uavs[0]
    table = table_text(fleet, u)
    said: list[str] = []
    with MockFleet([_cfg()]) as mocks, Link(mocks.urls[0]) as link:
        done = install_applet(link, 1, 1, u.name, table, say=said.append)
        fs = mocks.vehicles[0].ftp.fs.files
        script = mocks.vehicles[0].autopilot.script
        assert fs[f"/scripts/{APPLET.name}"] == APPLET.read_bytes()
        assert fs[f"/scripts/{TABLE_NAME}"] == table.encode()
        assert script is not None and script.error is None
        assert mocks.vehicles[0].autopilot.params["MVP_ENABLE"] == 0.0  # the applet made its parameters
    sizes = {p.path: (p.size, p.crc32, p.read_back) for p in done.files}
    assert sizes == {f"/scripts/{TABLE_NAME}": (len(table.encode()), ardupilot_crc32(table.encode()), True),
                     f"/scripts/{APPLET.name}": (len(APPLET.read_bytes()), ardupilot_crc32(APPLET.read_bytes()), True)}
    assert done.ready_text is not None and done.ready_text.startswith(f"MVP: v1: {u.name}, 81 rows")
    line = done.said()
    assert line.startswith(f"{u.name}: on-board clock: {TABLE_NAME} {len(table.encode())} B, {APPLET.name} ")
    assert "put and verified" in line and "0x" in line
    assert any("MAV_CMD_SCRIPTING" in s for s in said)
    print("\n" + line)


def test_install_on_an_sd_card_goes_to_apm_scripts(fleet):
    u = fleet.uavs[1]
    with MockFleet([_cfg(sd_card=True)]) as mocks, Link(mocks.urls[0]) as link:
        done = install_applet(link, 1, 1, u.name, table_text(fleet, u))
        assert f"/APM/scripts/{TABLE_NAME}" in mocks.vehicles[0].ftp.fs.files
    assert done.ready_text is not None and done.ready_text.startswith(f"MVP: v1: {u.name},")


@pytest.mark.parametrize("params, scripting, expected", [
    ({"SCR_ENABLE": 0.0}, True, "SCR_ENABLE 0): set SCR_ENABLE 1 and reboot"),
    ({"SCR_ENABLE": 1.0, "SCR_HEAP_SIZE": 65536.0}, True, "SCR_HEAP_SIZE 65536 bytes is too little"),
    ({}, False, "no Lua scripting (no SCR_ENABLE parameter"),
])
def test_install_refuses_without_scripting_and_puts_nothing(fleet, params, scripting, expected):
    u = fleet.uavs[0]
    with MockFleet([_cfg(params=params, scripting=scripting)]) as mocks, Link(mocks.urls[0]) as link:
        with pytest.raises(InstallRefused, match=expected.replace("(", r"\(").replace(")", r"\)")):
            install_applet(link, 1, 1, u.name, table_text(fleet, u))
        assert mocks.vehicles[0].ftp.fs.files == {}
        ap_params = mocks.vehicles[0].autopilot.params
        assert (ap_params["SCR_ENABLE"] if "SCR_ENABLE" in ap_params else None) == params.get("SCR_ENABLE")  # unchanged


def test_install_refuses_when_the_applet_reads_another_uavs_table(fleet):
    with MockFleet([_cfg()]) as mocks, Link(mocks.urls[0]) as link:
        with pytest.raises(InstallRefused, match="another UAV's table"):
            install_applet(link, 1, 1, fleet.uavs[0].name, table_text(fleet, fleet.uavs[1]))


def _fly(plane_sitl_dir, mocks, out, *extra):
    args = [sys.executable, "-m", "mavplan", "fly", str(plane_sitl_dir), "--link", f"uav1={mocks.urls[0]}",
            "--link", f"uav2={mocks.urls[1]}", "--no-live", "--no-figures", "--onboard-clock", "--tune-guidance", "off",
            "-o", str(out), *extra]
    return subprocess.run(args, capture_output=True, text=True, timeout=360)


def test_fly_onboard_clock_refuses_in_the_preflight_with_scripting_off(plane_sitl_dir, tmp_path):
    cfgs = [_cfg(0), _cfg(1, params={"SCR_ENABLE": 0.0})]
    with MockFleet(cfgs) as mocks:
        proc = _fly(plane_sitl_dir, mocks, tmp_path / "flight")
        armed = [v.autopilot.armed for v in mocks.vehicles]
    assert proc.returncode != 0, proc.stdout[-2000:]
    text = proc.stdout + proc.stderr
    assert "preflight failed, nothing armed" in text, text[-2000:]
    assert "uav2: --onboard-clock: Lua scripting is off (SCR_ENABLE 0)" in text, text[-2000:]
    assert "Traceback" not in text
    assert armed == [False, False]


def test_fly_onboard_clock_refuses_px4_in_the_preflight(tmp_path):
    out = tmp_path / "px4"
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / "missions/px4_sitl.yaml"), "-o", str(out), "--monte-carlo",
                    "0", "--no-figures"], check=True, capture_output=True)
    cfgs = [MockVehicleConfig(sysid=i + 1, fly=True, speedup=SPEEDUP, firmware=Firmware.PX4) for i in range(2)]
    with MockFleet(cfgs) as mocks:
        proc = _fly(out, mocks, tmp_path / "flight")
        armed = [v.autopilot.armed for v in mocks.vehicles]
    text = proc.stdout + proc.stderr
    assert proc.returncode != 0 and "preflight failed, nothing armed" in text, text[-2000:]
    assert "uav1: --onboard-clock: px4 has no Lua scripting" in text, text[-2000:]
    assert armed == [False, False]


@pytest.mark.timeout(400)
def test_fly_onboard_clock_puts_the_applet_itself_and_it_keeps_the_clock(plane_sitl_dir, tmp_path):
    """Nothing pre-placed in scripts/: the preflight puts the applet and each table; the applet releases."""
    out = tmp_path / "flight"
    with MockFleet([_cfg(0), _cfg(1)]) as mocks:
        proc = _fly(plane_sitl_dir, mocks, out)
        texts = [v.statustexts() for v in mocks.vehicles]
        errors = [v.autopilot.script.error if v.autopilot.script else "no script" for v in mocks.vehicles]
        params = [(v.autopilot.params["MVP_ENABLE"], v.autopilot.params["MVP_MODE"], v.autopilot.params["SCR_ENABLE"])
                  for v in mocks.vehicles]
    stdout = " ".join(proc.stdout.split())  # the console wraps at 80 columns
    mvp = "\n".join(f"{n}: {x}" for n, t in zip(("uav1", "uav2"), texts) for x in t if x.startswith("MVP"))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:] + mvp
    assert errors == [None, None]
    assert params == [(0.0, 0.0, 1.0), (0.0, 0.0, 1.0)]  # MVP_ restored; SCR_ENABLE never changed
    for name, t in zip(("uav1", "uav2"), texts):
        assert f"{name}: on-board clock: {TABLE_NAME} " in stdout and "put and verified" in stdout
        assert any(x.startswith(f"MVP: v1: {name}, 81 rows") for x in t), t
        assert any(x.startswith("MVP: release at t") for x in t), t
    report = json.loads((out / "flight.json").read_text())
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}
    ev = report["evaluation"]
    lines = [f"start spread {ev['start_spread_s']:.2f} s"] + [
        f"{n}: clock error p95 {r['clock_error_m']['p95']:.1f} m, arrival {r['arrival_error_s']:+.1f} s"
        for n, r in ev["uavs"].items()]
    print("\n" + "\n".join(lines))
    print("\n" + stdout[stdout.index("uav1: on-board clock"):][:400])
    assert ev["start_spread_s"] <= 2.0, lines
    assert ev["min_separation_m"] >= ev["d_min_m"]
    for r in ev["uavs"].values():
        assert r["clock_error_m"]["p95"] <= 80.0, lines
        assert r["arrival_error_s"] is not None and abs(r["arrival_error_s"]) <= 5.0, lines


def _upload(*args: str):
    from click.testing import CliRunner

    from mavplan.cli import cli

    return CliRunner().invoke(cli, ["upload", *args], catch_exceptions=False)


def test_upload_onboard_clock_sends_the_applet_and_the_table_without_flying(plane_sitl_dir):
    table = (plane_sitl_dir / "uav2.clock.txt").read_bytes()
    with MockFleet([_cfg(0, boot_offset_s=120.0)]) as mocks:  # booted: its mission storage is up
        port = mocks.urls[0].rsplit(":", 1)[1]
        result = _upload(str(plane_sitl_dir / "uav2.plan"), "--udp-out", f"127.0.0.1:{port}", "--sysid", "1", "--onboard-clock")
        fs = dict(mocks.vehicles[0].ftp.fs.files)
        ap = mocks.vehicles[0].autopilot
        state = (ap.armed, ap.params["MVP_ENABLE"] if "MVP_ENABLE" in ap.params else None,
                 ap.script is not None and ap.script.error is None)
    assert result.exit_code == 0, result.output
    assert fs[f"/scripts/{TABLE_NAME}"] == table and fs[f"/scripts/{APPLET.name}"] == APPLET.read_bytes()
    assert f"uav2: on-board clock: {TABLE_NAME} {len(table)} B, {APPLET.name} {len(APPLET.read_bytes())} B put and verified" \
        in " ".join(result.output.split())
    assert state == (False, 0.0, True)  # not armed, the applet running but off (the flight turns it on)


def test_upload_onboard_clock_refusals_are_clear(plane_sitl_dir, tmp_path):
    with MockFleet([_cfg(0, params={"SCR_ENABLE": 0.0}, boot_offset_s=120.0)]) as mocks:
        port = mocks.urls[0].rsplit(":", 1)[1]
        off = _upload(str(plane_sitl_dir / "uav1.plan"), "--udp-out", f"127.0.0.1:{port}", "--onboard-clock")
        files = dict(mocks.vehicles[0].ftp.fs.files)
    assert off.exit_code == 1, off.output
    assert "SCR_ENABLE 0" in " ".join(off.output.split()) and files == {}
    (tmp_path / "uav1.plan").write_bytes((plane_sitl_dir / "uav1.plan").read_bytes())  # no uav1.clock.txt beside it
    missing = _upload(str(tmp_path / "uav1.plan"), "--udp-out", "127.0.0.1:9", "--onboard-clock")
    assert missing.exit_code == 2, missing.output
    assert "uav1.clock.txt" in missing.output and "Traceback" not in missing.output
