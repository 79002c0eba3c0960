"""One reference table (rule_cases.json) for the ground keeper's rule and the applet's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mavplan.fly.clock import RuleLimits, along_track_rule
from mavplan.fly.onboard import APPLET
from mavplan.link.mock_vehicle.lua import lua_runtime

CASES = json.loads((Path(__file__).with_name("rule_cases.json")).read_text())


def _limits(case) -> dict:
    return {**CASES["limits"], **case.get("limits", {})}


@pytest.mark.parametrize("case", CASES["cases"], ids=[c["name"] for c in CASES["cases"]])
def test_python_rule_matches_the_reference(case):
    out = along_track_rule(case["error_m"], case["integral_m_s"], case["v_ff"], case["ratio"], RuleLimits(**_limits(case)),
                           course=case.get("course"), wind_ne=case.get("wind_ne"), still_ratio=case.get("still_ratio"))
    exp = case["expect"]
    assert out.wanted_ground == pytest.approx(exp["wanted_ground"], abs=1e-9)
    assert out.airspeed == pytest.approx(exp["airspeed"], abs=1e-9)
    assert out.integrate is exp["integrate"]


@pytest.fixture(scope="module")
def lua_rule():
    """The applet's M.rule, loaded with a minimal ArduPilot API (only what its top level needs)."""
    lua = lua_runtime()
    lua.execute("""
        MAVPLAN_EXPORT = {}
        param = {}
        function param:add_table() return true end
        function param:add_param() return true end
        function param:get() return nil end
    """)
    lua.execute(APPLET.read_text(encoding="utf-8"))
    return lua.globals().MAVPLAN_EXPORT.rule, lua


@pytest.mark.parametrize("case", CASES["cases"], ids=[c["name"] for c in CASES["cases"]])
def test_lua_rule_matches_the_reference(case, lua_rule):
    rule, lua = lua_rule
    table = lua.table_from
    lim = table(_limits(case))
    course = table(case["course"]) if "course" in case else None
    wind = table(case["wind_ne"]) if "wind_ne" in case else None
    wanted, air, integrate = rule(case["error_m"], case["integral_m_s"], case["v_ff"], case["ratio"], lim, course, wind,
                                  case.get("still_ratio"))
    exp = case["expect"]
    assert wanted == pytest.approx(exp["wanted_ground"], abs=1e-9)
    assert air == pytest.approx(exp["airspeed"], abs=1e-9)
    assert integrate is exp["integrate"]
