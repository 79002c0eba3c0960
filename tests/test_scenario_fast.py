"""The scenario schema's fast path (mavplan.scenario._FAST) against the pydantic schema it stands in for.

The fast path may only *accept* a document the pydantic schema accepts, and
then must give exactly the schema's normalized document (same keys in the
same order, same values with the same JSON types: 200 -> 200.0); anything it
is not sure of goes to the schema.  Checked on every example scenario, on a
minimal document (every default), and on random mutations of them (wrong
types, out-of-range numbers, NaN, bools, missing and unknown keys).
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from mavplan import scenario as scenario_module
from mavplan.scenario import _FAST, _NotSure
from mavplan.scenario_schema import validate_document

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
EXAMPLES = sorted(p for p in MISSIONS.glob("*.yaml") if "base" not in yaml.safe_load(p.read_text(encoding="utf-8")))  # sweep files aside
MINIMAL = {
    "version": 1,
    "name": "minimal",
    "time": {"horizon": 10, "slot": 1},
    "limits": {"v_max": 30, "h_min": 100, "h_max": 200},
    "radio": {"p_mean": 0.1, "p_peak": 0.2, "noise_dbm_per_hz": -169, "beta0_db": -30},
    "uavs": [{"name": "a", "start": [0, 0, 150], "end": [100, 0, 150]}],
    "ground_terminals": [{"name": "g", "position": {"lat": -35.36, "lon": 149.16}}],
}


def _fast(document):
    try:
        return _FAST(document)
    except _NotSure:
        return None


def _schema(document):
    try:
        return validate_document(document)
    except ValidationError:
        return None


def _same(a, b) -> bool:
    return json.dumps(a) == json.dumps(b)  # key order and int/float types count


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_every_example_takes_the_fast_path_with_the_schemas_result(path):
    document = yaml.safe_load(path.read_text(encoding="utf-8"))
    fast = _fast(document)
    assert fast is not None, "the fast path should vouch for a valid example"
    assert _same(fast, validate_document(document))


def test_the_defaults_are_the_schemas():
    fast = _fast(MINIMAL)
    assert fast is not None
    assert _same(fast, validate_document(MINIMAL))


def test_a_valid_file_loads_without_pydantic(tmp_path):
    """``parse_scenario`` of a valid file imports neither pydantic nor the schema module (fresh interpreter)."""
    import subprocess
    import sys

    code = (
        "import sys; from mavplan.scenario import load_scenario; "
        f"load_scenario({str(MISSIONS / 'paper.yaml')!r}); "
        "print(sorted(m for m in ('pydantic', 'mavplan.scenario_schema') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_models_are_still_reachable_from_mavplan_scenario():
    from mavplan.scenario_schema import ScenarioModel

    assert scenario_module.ScenarioModel is ScenarioModel
    with pytest.raises(AttributeError):
        scenario_module.NoSuchModel  # noqa: B018


def _slots(node, out):
    """Every (container, key) of a document, for mutation."""
    if isinstance(node, dict):
        for key in node:
            out.append((node, key))
            _slots(node[key], out)
    elif isinstance(node, list):
        for i in range(len(node)):
            out.append((node, i))
            _slots(node[i], out)
    return out


VALUES = [
    True, False, None, 0, 1, -1, 2, 7, 255, 256, 1000, 1001, 0.0, -0.0, 0.5, 1.5, 44.9, 90.0, 91, 180, 181,
    -90, -91, 1e300, 2**53, 2**60, math.nan, math.inf, -math.inf, "", "x", "uav1", "a b", "a\n", "60", "px4",
    "plane", "rtl", [], [1, 2], [1, 2, 3], [1.0, "2", 3], [True, 0, 0], [0, 0, 0, 0], {}, {"lat": 1, "lon": 2},
    {"lat": 100, "lon": 0}, {"lat": 1, "lon": 2, "alt": 3, "x": 0}, {"url": "udp:1", "sysid": 0},
    {"association": {"a": ["g"]}}, {"association": None}, {"a": [1]},
]


@st.composite
def mutated(draw):
    base = copy.deepcopy(draw(st.sampled_from([MINIMAL] + [yaml.safe_load(p.read_text(encoding="utf-8")) for p in EXAMPLES[:3]])))
    for _ in range(draw(st.integers(1, 3))):
        slots = _slots(base, [])
        container, key = draw(st.sampled_from(slots))
        action = draw(st.sampled_from(["set", "set", "set", "delete", "extra"]))
        if action == "set":
            container[key] = copy.deepcopy(draw(st.sampled_from(VALUES)))
        elif action == "delete" and isinstance(container, dict):
            del container[key]
        elif action == "extra" and isinstance(container, dict):
            # a copy, as for "set": a later mutation inside a shared VALUES entry changed the strategy itself
            # (hypothesis: FlakyStrategyDefinition, in a CI rehearsal)
            container[draw(st.sampled_from(["extra", "Name", "alt", "home", 1]))] = copy.deepcopy(draw(st.sampled_from(VALUES)))
    return base


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_the_fast_path_accepts_only_what_the_schema_accepts_and_agrees(document):
    fast = _fast(copy.deepcopy(document))
    if fast is None:
        return  # the schema decides: parse_scenario's behaviour is the schema's own
    schema = _schema(copy.deepcopy(document))
    assert schema is not None, f"fast path accepted a document the schema rejects: {document!r}"
    assert _same(fast, schema)


BOUNDARIES = [
    -181, -180, -179.5, -91, -90, -89.5, -1, -0.5, 0, 0.0, 1e-9, 0.49, 0.5, 0.51, 0.999, 1, 1.0, 2, 2.0, 2.01,
    89.9, 90, 90.1, 100, 179.9, 180, 180.5, 254, 255, 256, 999, 1000, 1001, True, "1", None,
]


def _full_documents():
    """Documents with every key present (the schema's own output round-trips), one with geodetic positions."""
    paper = validate_document(yaml.safe_load((MISSIONS / "paper.yaml").read_text(encoding="utf-8")))
    paper["uavs"][0]["home"] = [0.0, 0.0, 0.0]
    paper["uavs"][0]["firmware"] = "px4"
    geo = validate_document(MINIMAL)
    geo["vehicle"]["home"] = {"lat": -35.0, "lon": 149.0, "alt": 1.0}
    geo["jammers"] = [{"name": "j", "position": {"lat": -35.0, "lon": 149.0, "alt": 0.0}, "radius": 1.0, "power": 1.0}]
    return [paper, geo]


@pytest.mark.parametrize("which", [0, 1], ids=["paper", "geodetic"])
def test_every_leaf_at_every_boundary(which):
    """Each number (and name) of a full document set to each boundary value: the fast path agrees with the schema."""
    base = _full_documents()[which]
    leaf_slots = [n for n, (c, k) in enumerate(_slots(base, [])) if not isinstance(c[k], dict | list)]
    assert len(leaf_slots) > 40
    checked = 0
    for n in leaf_slots:
        for value in BOUNDARIES:
            document = copy.deepcopy(base)
            container, key = _slots(document, [])[n]  # the same slot in the copy
            container[key] = value
            fast = _fast(copy.deepcopy(document))
            if fast is None:
                continue
            checked += 1
            schema = _schema(copy.deepcopy(document))
            assert schema is not None, f"fast path accepted {value!r} at {key!r} (slot {n}) that the schema rejects"
            assert _same(fast, schema), f"{key!r} (slot {n}) = {value!r}"
    assert checked > 100
