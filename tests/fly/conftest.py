"""Plans made once per session: missions/plane_sitl.yaml (two UAVs, ArduPilot missions) and missions/px4_sitl.yaml (PX4)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def plane_sitl_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plane_sitl")
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / "missions/plane_sitl.yaml"), "-o", str(out),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    return out


@pytest.fixture(scope="session")
def fleet(plane_sitl_dir):
    from mavplan.fly.plan import load_fleet_plan

    return load_fleet_plan(plane_sitl_dir)


@pytest.fixture(scope="session")
def px4_sitl_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("px4_sitl")
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / "missions/px4_sitl.yaml"), "-o", str(out),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    return out
