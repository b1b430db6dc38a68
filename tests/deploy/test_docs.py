"""docs/keyspace.md stays true: regenerated from schemas/*.json it must match, and its links must resolve."""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
GENERATOR = ROOT / "scripts" / "gen_keyspace_doc.py"


@pytest.fixture(scope="module")
def gen():
    spec = importlib.util.spec_from_file_location("gen_keyspace_doc", GENERATOR)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_keyspace_reference_is_up_to_date(gen):
    assert (ROOT / "docs/keyspace.md").read_text() == gen.render(), \
        "docs/keyspace.md is stale: run .venv/bin/python scripts/gen_keyspace_doc.py and commit it"


def test_generator_is_deterministic(gen):
    assert gen.render() == gen.render()
    assert gen.main(["--check"]) == 0


def test_every_schema_is_documented_with_its_example(gen):
    text = gen.render()
    for path in sorted((ROOT / "schemas").glob("*.json")):
        assert f"(`schemas/{path.name}`)" in text, f"{path.name} has no section"
        schema = gen.load_schemas()[path.stem]
        for field in schema.get("properties", {}):
            assert f"| `{field}` |" in text, f"{path.name}: field {field} is missing"
    assert text.count("```json") == sum(len(s.get("examples", [])) for s in gen.load_schemas().values())


def test_links_resolve(gen):
    text = gen.render()
    anchors = set(re.findall(r'<a id="([^"]+)"></a>', text))
    for target in re.findall(r"\]\(#([^)]+)\)", text):
        assert target in anchors, f"broken link #{target}"


def test_key_table_covers_the_readme_key_space(gen):
    readme = (ROOT / "README.md").read_text()
    section = readme.split("### Key space", 1)[1].split("\n\n", 2)[1]
    readme_keys = {k for row in section.splitlines() if row.startswith("| `")
                   for k in re.findall(r"`([^`]+)`", row.split("|")[1])}
    ours = {k.suffix for k in gen.KEYS}
    assert len(readme_keys) >= 15, "could not read the README key table"
    missing = readme_keys - ours
    assert not missing, f"keys in the README but not in the generated reference: {sorted(missing)}"



def guide_commands(*guides: str) -> list[str]:
    """Every ``footstep ...`` command line in the guides' shell blocks, without comments, pipes and redirects."""
    out = []
    for guide in guides:
        text = (ROOT / "docs" / guide).read_text()
        for block in re.findall(r"```sh\n(.*?)```", text, re.S):
            for line in block.splitlines():
                cmd = re.split(r"\s[#|>&]", " " + line.split("#")[0] + " ")[0].strip()
                cmd = re.sub(r"^\.venv/bin/", "", cmd)
                if cmd.startswith("footstep "):
                    out.append(cmd)
    return out


GUIDE_COMMANDS = guide_commands("operator_guide.md", "integrator_guide.md")


def test_guides_show_commands():
    assert len(GUIDE_COMMANDS) >= 10


@pytest.mark.parametrize("command", GUIDE_COMMANDS)
def test_guide_command_parses_with_the_cli(command):
    from tests.deploy.test_compose import command_module, parser_for
    module, argv = command_module(command.split()[1:])
    parser = parser_for(module)
    if parser is None:
        pytest.skip(f"{module} does not exist yet")
    parser.parse_args(argv)
