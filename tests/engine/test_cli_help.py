"""The command line's help as a new user reads it: per-kind import help, described arguments, examples."""

from __future__ import annotations

import argparse

import pytest

from vsynth.cli import main, make_parser


def _help(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def _parsers(parser, path=()):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


def test_every_positional_argument_of_every_command_is_described():
    undescribed = []
    for path, parser in _parsers(make_parser()):
        for action in parser._actions:
            if not action.option_strings and not isinstance(action, argparse._SubParsersAction):
                if not (action.help or "").strip():
                    undescribed.append(f"vsynth {' '.join(path)} {action.dest}")
    assert not undescribed, undescribed


def test_top_level_help_has_an_example_for_every_command(capsys):
    out = _help([], capsys)
    examples = [line.strip() for line in out.split("examples", 1)[1].splitlines() if line.strip().startswith("vsynth ")]
    top = next(a for a in make_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for command in top.choices:
        assert any(e.split()[1] == command for e in examples), f"no example for 'vsynth {command}'"
    corpus = next(a for a in top.choices["corpus"]._actions if isinstance(a, argparse._SubParsersAction))
    for sub in corpus.choices:
        assert any(e.split()[1:3] == ["corpus", sub] for e in examples), f"no example for 'vsynth corpus {sub}'"


KIND_ONLY = {"meshes": {"--landmarks"}, "vocaset": {"--subject", "--trust-pickle", "--landmarks"},
             "ema": {"--channel-map"}}


@pytest.mark.parametrize("kind", sorted(KIND_ONLY))
def test_each_import_kind_shows_only_its_own_options(kind, capsys):
    out = _help(["corpus", "import", kind], capsys)
    assert out.startswith(f"usage: vsynth corpus import {kind}")
    mine = KIND_ONLY[kind]
    others = set().union(*KIND_ONLY.values()) - mine
    for opt in mine | {"--fps", "--labels", "--licence", "--lip-index", "--force", "--output"}:
        assert opt in out, opt
    for opt in others:
        assert opt not in out, opt
    source = out.split("positional arguments:", 1)[1].split("options:", 1)[0]
    assert "source" in source and len(source.split("source", 1)[1].strip()) > 10   # described


def test_import_lists_its_kinds_and_refuses_another_kinds_option(capsys):
    out = _help(["corpus", "import"], capsys)
    for kind in KIND_ONLY:
        assert kind in out
    with pytest.raises(SystemExit) as exc:
        main(["corpus", "import", "meshes", "capture/", "-o", "out/", "--channel-map", "x=1,2,3"])
    assert exc.value.code == 2
    assert "--channel-map" in capsys.readouterr().err


def test_score_and_doctor_are_commands_with_help(capsys):
    out = _help(["score"], capsys)
    for opt in ("--lip-index", "--upper-index", "--fps", "--trim", "--pad", "--units", "--json", "--csv"):
        assert opt in out
    assert "--json" in _help(["doctor"], capsys)
