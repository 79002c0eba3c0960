"""The documentation a user reads (README.md, docs/*.md) against the code it describes.

* every relative link (and its #anchor) points to an existing file and heading;
* nothing sends the reader to files an installed package does not have;
* the scenario key tables of docs/scenario.md are the schema's keys, with its defaults;
* the solution key tables of docs/solution.md are the keys ``solution.json`` really has;
* every command and option of the ``mavplan`` command line is in docs/cli.md.

A failure here means a page has fallen behind the code (or the reverse): fix the page.
"""

from __future__ import annotations

import re
import typing
from pathlib import Path

import click
import pytest
import yaml
from pydantic import BaseModel

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]

_FENCE = re.compile(r"^\s*(```|~~~)")
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def _prose_lines(text: str) -> list[str]:
    """The lines of a Markdown text outside fenced code blocks."""
    out, fenced = [], False
    for line in text.splitlines():
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append(line)
    return out


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in _prose_lines(path.read_text(encoding="utf-8")):
        m = _HEADING.match(line)
        if not m:
            continue
        slug = _slug(m.group(2))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _links(path: Path) -> list[str]:
    return [m.group(1) for line in _prose_lines(path.read_text(encoding="utf-8")) for m in _LINK.finditer(line)]


def test_the_pages_exist():
    names = {p.name for p in PAGES}
    for page in ("index.md", "model.md", "scenario.md", "solution.md", "missions.md", "cli.md", "link.md"):
        assert page in names, f"docs/{page} is missing"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page: Path):
    broken = []
    for target in _links(page):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = (page.parent / file_part).resolve() if file_part else page
        if not dest.exists():
            broken.append(f"{target}: no such file {dest}")
            continue
        if anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    assert not broken, f"{page.relative_to(ROOT)}: " + "; ".join(broken)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_page_points_outside_the_project(page: Path):
    text = page.read_text(encoding="utf-8")
    for outside in ("../shared", "/work/shared", "MODEL.md", "DESIGN.md", "MAVLINK.md", "paper.txt"):
        assert outside not in text, f"{page.relative_to(ROOT)} mentions {outside!r}, which a user does not have"


# --------------------------------------------------------------------------- tables


def _key_tables(path: Path, header_start: str) -> list[list[str]]:
    """Rows (as cell lists) of the tables whose header row starts with ``header_start``."""
    rows: list[list[str]] = []
    inside = False
    for line in _prose_lines(path.read_text(encoding="utf-8")):
        stripped = line.strip()
        if not stripped.startswith("|"):
            inside = False
            continue
        cells = [c.strip() for c in stripped.strip("|").split("|")]
        if stripped.startswith(header_start):
            inside = True
            continue
        if inside and not set(stripped) <= set("|- "):
            rows.append(cells)
    return rows


def _code(cell: str) -> str | None:
    m = re.fullmatch(r"`([^`]+)`", cell)
    return m.group(1) if m else None


def _model_fields(model: type[BaseModel], prefix: str = "") -> dict[str, object]:
    """Every key path of a pydantic model (``uavs[].link.sysid``) -> its FieldInfo."""
    out: dict[str, object] = {}
    for name, info in model.model_fields.items():
        path = prefix + name
        out[path] = info
        for sub, suffix in _nested_models(info.annotation):
            if sub.__name__ == "GeoPosition":
                continue  # a position form, documented in prose
            out.update(_model_fields(sub, path + suffix + "."))
    return out


def _nested_models(annotation) -> list[tuple[type[BaseModel], str]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [(annotation, "")]
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        return _nested_models(args[0])
    if origin is list:
        return [(m, "[]" + s) for m, s in _nested_models(args[0])]
    found = []
    for arg in args:
        found += _nested_models(arg)
    return found


def test_scenario_tables_list_every_key_of_the_schema_with_its_default():
    from mavplan.scenario import ScenarioModel

    fields = _model_fields(ScenarioModel)
    rows = _key_tables(DOCS / "scenario.md", "| key | type | default |")
    documented = {_code(r[0]): r for r in rows if _code(r[0])}
    assert set(documented) == set(fields), (
        f"missing from docs/scenario.md: {sorted(set(fields) - set(documented))}; "
        f"not in the schema: {sorted(set(documented) - set(fields))}"
    )
    wrong = []
    for path, info in fields.items():
        cell = documented[path][2]
        if info.is_required():
            if cell != "required":
                wrong.append(f"{path}: documented {cell!r}, the schema requires it")
            continue
        if cell == "required":
            wrong.append(f"{path}: documented as required, the schema defaults to {info.default!r}")
            continue
        literal = _code(cell)
        if isinstance(info.default, BaseModel) or literal is None:
            continue  # a section's default (its keys' defaults are checked one by one)
        if yaml.safe_load(literal) != info.default:
            wrong.append(f"{path}: documented default {literal}, the schema's is {info.default!r}")
    assert not wrong, "; ".join(wrong)


@pytest.fixture(scope="module")
def solution_document():
    """A real solution.json document (the paper's scenario, no-opt) and its checker block."""
    from mavplan.check import check_solution
    from mavplan.optimize import optimize
    from mavplan.scenario import load_scenario

    scenario = load_scenario(ROOT / "missions" / "paper.yaml")
    from mavplan.bound import throughput_bound

    solution = optimize(scenario, "no-opt")
    solution.check = check_solution(solution, scenario, monte_carlo=4).to_json()
    solution.bound = throughput_bound(scenario, "reachable", tolerance=0.1).to_json(solution.throughput_bits_per_hz)
    solution.effort = "quick"  # what `mavplan plan` writes for the joint scheme
    return solution.to_json()


def test_solution_tables_list_exactly_the_keys_the_code_writes(solution_document):
    doc = solution_document
    rows = _key_tables(DOCS / "solution.md", "| key | type | meaning |")
    documented = {_code(r[0]) for r in rows if _code(r[0])}
    written = set(doc)
    written |= {f"uavs[].{k}" for u in doc["uavs"] for k in u}
    written |= {f"history[].{k}" for h in doc["history"] for k in h} | {"history[].relative_change"}
    written |= {f"check.{k}" for k in doc["check"]}
    written |= {f"solver.{k}" for k in doc["solver"]}
    written |= {f"bound.{k}" for k in doc["bound"]}
    assert documented == written, (
        f"missing from docs/solution.md: {sorted(written - documented)}; "
        f"not written by the code: {sorted(documented - written)}"
    )


def test_solution_page_names_the_margin_and_monte_carlo_fields(solution_document):
    text = (DOCS / "solution.md").read_text(encoding="utf-8")
    check = solution_document["check"]
    for key in list(check["margins"][0]) + list(check["monte_carlo"]) + list(check["tolerances"]):
        assert f"`{key}`" in text, f"docs/solution.md does not name check field {key!r}"


# --------------------------------------------------------------------------- command line


def _cli_sections() -> dict[str, str]:
    """docs/cli.md split at its ``## `mavplan CMD` `` headings."""
    text = (DOCS / "cli.md").read_text(encoding="utf-8")
    parts = re.split(r"^## `mavplan ([a-z-]+)`\s*$", text, flags=re.M)
    return {parts[i]: parts[i + 1] for i in range(1, len(parts) - 1, 2)}


def test_every_command_and_option_is_in_the_cli_page():
    from mavplan.cli import cli

    sections = _cli_sections()
    missing = []
    for name, command in cli.commands.items():
        if name not in sections:
            missing.append(f"command {name}")
            continue
        for param in command.params:
            if not isinstance(param, click.Option):
                continue
            for opt in param.opts + param.secondary_opts:
                if opt in ("-h", "--help"):
                    continue
                if not re.search(rf"`{re.escape(opt)}[ `]", sections[name]):
                    missing.append(f"{name} {opt}")
    assert not missing, "not documented in docs/cli.md: " + ", ".join(missing)


def test_the_scenario_examples_are_valid_and_the_first_is_missions_paper_yaml():
    from mavplan.scenario import load_scenario, parse_scenario

    text = (DOCS / "scenario.md").read_text(encoding="utf-8")
    blocks = re.findall(r"^```yaml\n(.*?)^```", text, flags=re.S | re.M)
    assert len(blocks) >= 2, "docs/scenario.md should show the paper's scenario and a minimal one"
    scenarios = [parse_scenario(yaml.safe_load(b), source=f"docs/scenario.md example {i + 1}") for i, b in enumerate(blocks)]
    assert scenarios[0].document == load_scenario(ROOT / "missions" / "paper.yaml").document


def test_the_cli_page_shows_each_options_default():
    from mavplan.cli import cli

    sections = _cli_sections()
    wrong = []
    for name, command in cli.commands.items():
        rows: dict[str, str] = {}
        for line in _prose_lines(sections.get(name, "")):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if line.startswith("| `-") and len(cells) >= 2:
                for opt in re.findall(r"`(-[-\w]+)", cells[0]):
                    rows[opt] = cells[1]
        for param in command.params:
            if not isinstance(param, click.Option) or param.is_flag or param.multiple:
                continue
            if not isinstance(param.default, (int, float, str)):
                continue  # no default (None, or click's UNSET sentinel): the page says what happens instead
            cell = rows.get(param.opts[-1])
            if cell is None:
                wrong.append(f"{name} {param.opts[-1]}: no table row")
                continue
            literal = _code(cell)
            if literal is None or yaml.safe_load(literal) != param.default:
                wrong.append(f"{name} {param.opts[-1]}: documented default {cell!r}, the command's is {param.default!r}")
    assert not wrong, "; ".join(wrong)


def test_the_readme_map_has_a_line_for_every_module():
    """Every module of the package has its line in the README's map (package ``__init__`` files may)."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    mapped = set(re.findall(r"^\| `(mavplan/[\w/]+\.py)` \|", text, flags=re.M))
    files = {p.relative_to(ROOT).as_posix() for p in (ROOT / "mavplan").rglob("*.py")}
    required = {f for f in files if not f.endswith("/__init__.py") and f != "mavplan/__main__.py"}
    assert not required - mapped, f"modules missing from the README's map: {sorted(required - mapped)}"
    assert not mapped - files, f"the README's map names modules that do not exist: {sorted(mapped - files)}"
