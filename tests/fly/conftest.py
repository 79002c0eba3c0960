"""Plans made once per session: missions/plane_sitl.yaml (two UAVs, ArduPilot missions) and missions/px4_sitl.yaml (PX4)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _planned(tmp_path_factory, scenario: str) -> Path:
    """``mavplan plan missions/<scenario>.yaml`` into a fresh directory (no Monte Carlo, no figures)."""
    out = tmp_path_factory.mktemp(scenario)
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / f"missions/{scenario}.yaml"), "-o", str(out),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    return out


@pytest.fixture(scope="session")
def plane_sitl_dir(tmp_path_factory) -> Path:
    return _planned(tmp_path_factory, "plane_sitl")


@pytest.fixture(scope="session")
def fleet(plane_sitl_dir):
    from mavplan.fly.plan import load_fleet_plan

    return load_fleet_plan(plane_sitl_dir)


@pytest.fixture(scope="session")
def px4_sitl_dir(tmp_path_factory) -> Path:
    return _planned(tmp_path_factory, "px4_sitl")
