"""The one YAML loader of scenario and calibration files (model.yaml_files): JSON numbers, and
what it refuses, naming where: aliases, duplicate keys, deep nesting, non-UTF-8 bytes, files that
are not regular or too large. The LibYAML and pure Python parsers give the same answers."""

from __future__ import annotations

import json
import os

import pytest
import yaml
from conftest import REPO_ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from needle_planner.model.plan import InputError
from needle_planner.model.yaml_files import (
    LOADERS,
    MAX_DEPTH,
    MAX_FILE_BYTES,
    load_yaml,
    load_yaml_file,
    yaml_problem,
)

BUNDLED = sorted((REPO_ROOT / "config").rglob("*.yaml"))


def answer(text: str, loader) -> tuple[str, object]:
    """('data', the data) or ('refused', the message) of one loader."""
    try:
        return "data", load_yaml(text, loader)
    except yaml.MarkedYAMLError as error:
        return "refused", yaml_problem(error)


def test_libyaml_is_used_when_present():
    # The pinned PyYAML wheel has LibYAML: both loaders are compared here.
    assert yaml.__with_libyaml__
    assert [loader.__name__ for loader in LOADERS] == ["CLoader", "PythonLoader"]


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.name)
def test_both_loaders_read_the_bundled_files_alike(path):
    text = path.read_text()
    answers = [answer(text, loader) for loader in LOADERS]
    assert answers[0][0] == "data"
    assert all(a == answers[0] for a in answers)


@pytest.mark.parametrize("text, value", [
    ("x: 3e-2", 0.03), ("x: 1.0e3", 1000.0), ("x: 1E+2", 100.0), ("x: 7", 7), ("x: '3e-2'", "3e-2"),
])
def test_json_exponent_numbers_are_floats(text, value):
    for loader in LOADERS:
        assert load_yaml(text, loader) == {"x": value}


@pytest.mark.parametrize("text, refused", [
    ("a: &x [1, 2]\nb: *x\n", "line 1, column 4: anchor &x: anchors and aliases are not accepted"),
    ("a: [*x]\n", "line 1, column 5: alias *x: anchors and aliases are not accepted"),
    ("a: 1\nb: 2\na: 3\n", "line 3, column 1: key 'a' given twice"),
    ("e:\n  p: {x: 1, x: 1}\n", "line 2, column 13: key 'x' given twice"),
    ("a: {<<: {b: 1}, c: 2}\n", "line 1, column 5: merge keys (<<) are not accepted"),
    ("a: " + "[" * (MAX_DEPTH + 5) + "]" * (MAX_DEPTH + 5),
     f"line 1, column {MAX_DEPTH + 3}: nested deeper than {MAX_DEPTH} levels"),
    ("a: " + "9" * 5000, "line 1, column 4: an integer of 5000 characters, too long to read"),
])
def test_what_is_refused_is_named_with_its_line_and_column_by_both_loaders(text, refused):
    for loader in LOADERS:
        assert answer(text, loader) == ("refused", refused), loader.__name__


def test_an_alias_bomb_is_refused_at_its_first_anchor():
    # Eight levels of nine aliases: 43 million elements once expanded (issue 13, item 8).
    items = ["&a0 [0.0, 0.0]"] + [f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]"
                                  for i in range(1, 9)]
    text = "entry:\n  position: [" + ", ".join(items) + "]\n"
    assert len(text) < 600
    for loader in LOADERS:
        assert answer(text, loader) == (
            "refused", "line 2, column 14: anchor &a0: anchors and aliases are not accepted")


def test_deep_nesting_is_refused_before_it_is_parsed_to_its_end():
    # LibYAML's own composer would crash the process on this; its scanner is quadratic in the
    # depth, so the refusal must come at the limit, not after the whole text.
    text = "[" * 200_000 + "]" * 200_000
    for loader in LOADERS:
        assert answer(text, loader)[0] == "refused"


TEXT = st.characters(blacklist_categories=("Cs", "Cc", "Zl", "Zp"))


@given(st.recursive(
    st.none() | st.booleans() | st.integers(-10**30, 10**30)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(TEXT, max_size=8),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(TEXT, max_size=6), children, max_size=4),
    max_leaves=20))
@settings(max_examples=150, deadline=None)
def test_both_loaders_read_any_json_document_as_json_does(document):
    # JSON is YAML (json's escapes of astral characters as surrogate pairs aside, which YAML
    # does not read; they are left as UTF-8 here).
    for text in (json.dumps({"d": document}, ensure_ascii=False),
                 json.dumps({"d": document}, ensure_ascii=False, indent=1)):
        assert [answer(text, loader) for loader in LOADERS] == [("data", json.loads(text))] * 2


@given(st.text(alphabet=st.sampled_from("ab:-[]{},&*!'\" \n1e.#<"), max_size=40))
@settings(max_examples=300, deadline=None)
def test_both_loaders_agree_on_whether_any_text_is_accepted(text):
    kinds = []
    for loader in LOADERS:
        try:
            load_yaml(text, loader)
            kinds.append("data")
        except yaml.YAMLError:
            kinds.append("error")
    assert len(set(kinds)) == 1, (text, kinds)


def load(path):
    return load_yaml_file(path, InputError, "the scenario")


def test_bytes_that_are_not_utf8_are_named_with_the_file_and_offset(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("needle: {min_radius: 0.03}\n# caf\xe9\n".encode("latin-1"))
    with pytest.raises(InputError, match=rf"^{path}: not UTF-8 text: byte 0xe9 at offset 32$"):
        load(path)


def test_a_file_over_the_size_limit_is_refused(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_bytes(b"#" * (MAX_FILE_BYTES + 1))
    with pytest.raises(InputError, match=f"larger than the limit of {MAX_FILE_BYTES} bytes"):
        load(path)
    path.write_bytes(b"#" * MAX_FILE_BYTES)
    assert load(path) is None


@pytest.mark.parametrize("kind, make", [
    ("a directory", lambda p: p.mkdir()),
    ("a FIFO", os.mkfifo),
])
def test_what_is_not_a_regular_file_is_refused_without_blocking(tmp_path, kind, make):
    path = tmp_path / "not_a_file.yaml"
    make(path)
    with pytest.raises(InputError, match=f"cannot read the scenario: {kind}, not a regular file"):
        load(path)


def test_a_device_is_refused_without_being_read():
    with pytest.raises(InputError, match="/dev/zero: cannot read the scenario: a character device"):
        load("/dev/zero")

