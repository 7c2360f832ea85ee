"""Library errors name their field in the library's words; a command shows the option that sets it instead."""

from __future__ import annotations

import importlib

import pytest

from fadnet_nas.cli import FLAGS, VERBS, command_message, run
from fadnet_nas.errors import UsageError
from fadnet_nas.search.study import make_storage

from ..test_layout import _options, _parser


def test_the_library_names_the_thing_and_the_command_the_option(capsys):
    with pytest.raises(UsageError) as error:
        make_storage("not-a-url")
    assert str(error.value).startswith("storage URL: 'not-a-url' is not a database URL") and "--" not in str(error.value)
    assert error.value.field == "storage URL"
    assert command_message(error.value).startswith("--storage: 'not-a-url' is not a database URL")

    search = importlib.import_module(VERBS["search"][0]).main
    assert run(search, ["--budget-ms", "66", "--device", "agx", "--storage", "not-a-url", "--accuracy", "proxy",
                        "--proxy-device", "nope"]) == 2
    assert capsys.readouterr().err.startswith("error: --proxy-device: 'nope' is not a torch device")


def test_a_field_without_an_option_keeps_its_words():
    error = UsageError("'x' is wrong", field="something else")
    assert str(error) == command_message(error) == "something else: 'x' is wrong"


@pytest.mark.parametrize("field, flags", sorted(FLAGS.items()))
def test_every_mapped_option_exists_in_a_command(field, flags):
    known = set()
    for verb in VERBS:
        known |= set(_options(_parser(verb)))
        if verb == "evaluate":  # a deprecated spelling is hidden from --help but still named in its errors
            known.add("--synthetic-size")
    assert {f if f.startswith("--") else f"--{f}" for f in flags.split("/")} <= known, field
