"""What the scripts that run `aramvs infer` in-process with instruments share: the command after
``--``, and attributes replaced for the run and put back after it.

Used by bench/loop_timers.py, bench/profile_loop.py and bench/startup_timeline.py.
"""
from __future__ import annotations

import argparse
import sys
from typing import Callable


def own_and_command(argv: list[str], usage: str) -> tuple[list[str], list[str]] | None:
    """``argv`` split at its first ``--`` into the script's own arguments and the command
    after it; without ``--`` the ``usage`` is printed to stderr and None returned."""
    if "--" not in argv:
        print(usage, file=sys.stderr)
        return None
    cut = argv.index("--")
    return argv[:cut], argv[cut + 1:]


def check_infer(p: argparse.ArgumentParser, command: list[str]) -> None:
    """The command must be `infer ...` (exits through ``p.error`` otherwise)."""
    if not command or command[0] != "infer":
        p.error("the command after -- must be `infer SCENE --out DIR ...`")


class Patches:
    """Attributes of modules and classes replaced for a while, put back in reverse order."""

    def __init__(self):
        self._originals: list[tuple[object, str, object, bool]] = []  # (owner, attr, what was there, own)

    def replace(self, owner, attr: str, make: Callable[[Callable], Callable]) -> None:
        """``owner.attr`` becomes ``make(raw)``, ``raw`` the function that was there (a
        static method's function; the method a class inherits, which :meth:`restore` then
        finds again by deleting the replacement)."""
        own = not isinstance(owner, type) or attr in owner.__dict__
        fn = owner.__dict__[attr] if isinstance(owner, type) and own else getattr(owner, attr)
        self._originals.append((owner, attr, fn, own))
        raw = fn.__func__ if isinstance(fn, staticmethod) else fn
        new = make(raw)
        setattr(owner, attr, staticmethod(new) if isinstance(fn, staticmethod) else new)

    def restore(self) -> None:
        """Put everything back, the last replaced first."""
        while self._originals:
            owner, attr, fn, own = self._originals.pop()
            if own:
                setattr(owner, attr, fn)
            else:  # inherited: the replacement goes, the base class's is found again
                delattr(owner, attr)
