"""The command line explains itself: every subcommand and every option has help text."""
from __future__ import annotations

import argparse

import pytest

from aramvs.cli.main import build_parser


def _commands():
    ap = build_parser()
    (sub,) = [a for a in ap._actions if isinstance(a, argparse._SubParsersAction)]
    out = []
    for name, p in sub.choices.items():
        out.append((name, p))
        for a in p._actions:  # nested subcommands (e.g. 'aramvs import colmap')
            if isinstance(a, argparse._SubParsersAction):
                out += [(f"{name} {n}", q) for n, q in a.choices.items()]
    return out


COMMANDS = _commands()


class TestCliHelp:
    def test_all_subcommands_present(self):
        names = {n.split()[0] for n, _ in COMMANDS}
        assert {"synth", "train", "infer", "fuse", "eval", "reconstruct", "demo", "bench"} <= names

    @pytest.mark.parametrize("name,parser", COMMANDS, ids=[n for n, _ in COMMANDS])
    def test_every_option_has_help(self, name, parser):
        missing = [a.option_strings or a.dest for a in parser._actions
                   if not isinstance(a, argparse._SubParsersAction) and a.dest != "help"
                   and not (a.help and a.help.strip()) and a.help != argparse.SUPPRESS]
        assert not missing, f"aramvs {name}: options without help: {missing}"
        assert parser.description and parser.description.strip(), f"aramvs {name} has no description"

    def test_fuse_and_reconstruct_share_thresholds(self):
        parsers = dict(COMMANDS)
        opts = lambda p: {s for a in p._actions for s in a.option_strings}  # noqa: E731
        fusion = {"--mode", "--conf", "--min-views", "--reproj", "--rel-depth", "--dyn-levels", "--dist-base",
                  "--rel-base", "--max-sources", "--average"}
        assert fusion <= opts(parsers["fuse"]) and fusion <= opts(parsers["reconstruct"])
