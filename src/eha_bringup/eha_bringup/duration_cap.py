"""`EHA_MAX_DURATION_S`: one cap on every run duration of the `eha` CLI (for developers and tests).

Set, it caps each duration option the CLI parses (`--duration` and `--*-duration` of every command:
`eha run`, `eha experiments`, `eha faults`, `eha compare-controllers`, `eha sim`, `eha record`,
`eha topic hz`, and a bench target's `--duration` / `--*-duration`): a given value above the cap
becomes the cap, and an unset one (the scenario's duration, or "until Ctrl-C" for `eha record` /
`eha topic hz`) becomes the cap too. The commands do what they say,
only shorter; each one it shortens says so on stderr. The documentation tests
(test/test_docs_commands.py) run the documented commands with it, so the docs need not show it.
Unset (the normal case): nothing changes.
"""

from __future__ import annotations

import argparse
import math
import os

from eha_bringup.errors import CommandError

ENV = "EHA_MAX_DURATION_S"


def max_duration() -> float | None:
    """The cap in s from the environment, or None when unset; CommandError when it is not a positive number."""
    raw = os.environ.get(ENV, "").strip()
    if not raw:
        return None
    try:
        cap = float(raw)
    except ValueError:
        raise CommandError(f"{ENV}={raw!r} is not a number of seconds (unset it, or e.g. {ENV}=5)") from None
    if not (cap > 0.0 and math.isfinite(cap)):
        raise CommandError(f"{ENV}={raw!r} must be a finite number of seconds > 0")
    return cap


def duration_options(args: argparse.Namespace) -> list[str]:
    """The parsed duration options of a command (`duration`, `*_duration`)."""
    return [k for k in vars(args) if k == "duration" or k.endswith("_duration")]


def apply_cap(args: argparse.Namespace, cap: float | None) -> list[str]:
    """Cap every duration option of `args` in place at `cap` s; returns one note per option changed."""
    if cap is None:
        return []
    notes = []
    for name in duration_options(args):
        value = getattr(args, name)
        if value is not None and not isinstance(value, int | float):
            continue
        if value is None or value > cap:
            setattr(args, name, cap)
            was = "unset" if value is None else f"{value:g} s"
            notes.append(f"--{name.replace('_', '-')} {cap:g} s (was {was}; {ENV}={cap:g})")
    return notes
