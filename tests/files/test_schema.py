"""The one schema checker every YAML reader uses, and safe file names."""

from __future__ import annotations

import pytest

from fadnet_nas.errors import SpecError, UsageError
from fadnet_nas.files import Fields
from fadnet_nas.files.names import safe_name


def test_unknown_keys_are_named_with_the_closest_known_one():
    fields = Fields("f.yaml", error=SpecError).at("correlation")
    with pytest.raises(SpecError, match=r"^f\.yaml: correlation\.strid: unknown key \(did you mean 'stride'\?\)$"):
        fields.mapping({"strid": 8}, ["stride", "range"])


@pytest.mark.parametrize("call, message", [
    (lambda f: f.integer("n", True), "n: expected an integer, got True"),
    (lambda f: f.integer("n", 0), "n: must be >= 1, got 0"),
    (lambda f: f.integer("n", 65, maximum=64), "n: must be <= 64, got 65"),
    (lambda f: f.number("x", float("inf")), "x: expected a finite number, got inf"),
    (lambda f: f.number("x", 0, positive=True), "x: must be > 0, got 0"),
    (lambda f: f.string("s", 3), "s: expected a string, got 3"),
    (lambda f: f.boolean("b", "yes"), "b: expected true or false, got 'yes'"),
    (lambda f: f.sequence("l", [1], length=2), "l: expected 2 values, got 1"),
    (lambda f: f.present({}, "k"), "k: missing"),
])
def test_each_check_is_one_line_naming_file_and_key(call, message):
    with pytest.raises(SpecError) as info:
        call(Fields("f.yaml", error=SpecError))
    assert str(info.value) == f"f.yaml: {message}"


@pytest.mark.parametrize("text, expected", [
    ("agx 66ms", "agx-66ms"), ("../../x", "x"), ("/abs/path", "abs-path"), ("a/b/x", "a-b-x"), ("fadnet++", "fadnet++"),
    (".hidden", "hidden"), ("a..b", "a.b"),
])
def test_safe_names_stay_in_their_folder(text, expected):
    assert safe_name(text) == expected


def test_a_name_with_nothing_usable_is_refused():
    with pytest.raises(UsageError, match="variant names: '//' has no characters usable"):
        safe_name("//", "variant names")
