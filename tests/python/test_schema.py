"""`coordinator schema` checked with a real JSON Schema validator (jsonschema,
draft 2020-12): it is a valid schema; every shipped job file validates; and a
job file broken in its structure (an unknown key or section, a wrong type, a
value outside an enumeration, a missing required key) is refused by the schema
and by the loader alike. Errors only the compiler sees (a name that does not
resolve) pass the schema and stop at load: the test shows that boundary too."""

import json
import os
import subprocess
import tomllib
from pathlib import Path

import jsonschema
import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("LEAP_BIN_DIR", REPO / "target" / "debug"))
JOBS = sorted((REPO / "jobs").glob("*.toml"))


def coordinator(*args):
    return subprocess.run([str(BIN / "coordinator"), *args], cwd=REPO, capture_output=True, text=True)


@pytest.fixture(scope="module")
def validator():
    result = coordinator("schema")
    assert result.returncode == 0, result.stderr
    schema = json.loads(result.stdout)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_the_committed_copy_is_what_the_command_prints(validator):
    committed = json.loads((REPO / "docs" / "job-schema.json").read_text())
    assert committed == validator.schema


@pytest.mark.parametrize("job", JOBS, ids=lambda p: p.name)
def test_every_shipped_job_file_validates(validator, job):
    errors = [e.message for e in validator.iter_errors(tomllib.loads(job.read_text()))]
    assert errors == [], f"{job.name}: {errors}"


def mutate(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


HANOI = (REPO / "jobs" / "hanoi.toml").read_text()
# (what is broken, the broken text): each is refused by both.
STRUCTURAL = [
    ("an unknown section", HANOI + "\n[extras]\nx = 1\n"),
    ("a misspelt key", mutate(HANOI, "seed = 0\n", "seed = 0\ndemos_per_transtion = 3\n")),
    ("a number written as text", mutate(HANOI, "demos_per_transition = 10", 'demos_per_transition = "ten"')),
    ("a kind that does not exist", mutate(HANOI, 'kind = "stack"', 'kind = "heap"')),
    ("a missing required key", mutate(HANOI, 'name = "hanoi"\n', "")),
    ("an attribute that is a list", mutate(HANOI, "attrs = { radius = 0.030 }", 'attrs = { radius = [0.03] }')),
    ("a tolerance without its yaw", mutate(HANOI, "tolerance = { position_m = 0.01, yaw_deg = 15.0 }",
                                           "tolerance = { position_m = 0.01 }")),
]


@pytest.mark.parametrize("what,text", STRUCTURAL, ids=[w for w, _ in STRUCTURAL])
def test_a_structural_error_is_refused_by_the_schema_and_the_loader(validator, tmp_path, what, text):
    job = tmp_path / "hanoi.toml"
    job.write_text(text)
    loaded = coordinator("plan", str(job))
    assert loaded.returncode != 0, f"the loader took {what}"
    errors = list(validator.iter_errors(tomllib.loads(text)))
    assert errors, f"the schema took {what}"


def test_a_name_that_does_not_resolve_is_the_loaders_to_refuse(validator, tmp_path):
    text = mutate(HANOI, 'brown = ["green", "yellow", "gray"]', 'brown = ["green", "yellow", "purple"]')
    assert list(validator.iter_errors(tomllib.loads(text))) == []
    job = tmp_path / "hanoi.toml"
    job.write_text(text)
    loaded = coordinator("plan", str(job))
    assert loaded.returncode != 0 and "purple" in loaded.stderr, loaded.stderr
