"""Every schema is a valid 2020-12 schema and its examples validate."""
import json

import pytest
from jsonschema import Draft202012Validator

from common.model.errors import ServiceError
from common.model.schemas import SCHEMA_DIR, validate

SCHEMAS = sorted(p.stem for p in SCHEMA_DIR.glob("*.json"))


def test_there_are_schemas():
    assert {"pose", "feet", "step", "step_plan", "parameter_set", "error"} <= set(SCHEMAS)


@pytest.mark.parametrize("name", SCHEMAS)
def test_schema_is_valid_and_examples_validate(name):
    schema = json.loads((SCHEMA_DIR / f"{name}.json").read_text())
    Draft202012Validator.check_schema(schema)
    assert schema.get("$schema") == "https://json-schema.org/draft/2020-12/schema"
    assert schema.get("examples"), f"{name} has no example"
    for ex in schema["examples"]:
        validate(name, ex)


def test_violation_names_the_field():
    with pytest.raises(ServiceError) as e:
        validate("feet", {"left": {"leg": "left", "pose": {"position": [0, 0]}}, "right": {}})
    assert e.value.path.startswith("/left/pose/position") or e.value.path.startswith("/right")
