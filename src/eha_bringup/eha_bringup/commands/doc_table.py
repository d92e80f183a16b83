"""A results table a command can also write into a tracked document (`--write-docs [PATH]`), between markers.

`eha faults` and `eha compare-controllers` write their tables to `results/` by default; only `--write-docs`
touches docs/ (a run with other options must not overwrite a figure the docs state). The document is checked
before the runs (it exists and holds the marker block), so minutes of runs never end in "no marker".
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from eha_bringup.errors import CommandError


def default_doc(name: str) -> Path:
    """docs/<name> of the repository the configuration comes from."""
    from eha_common.schema import config_dir

    return config_dir().parent / "docs" / name


def add_write_docs_arguments(p: argparse.ArgumentParser, doc_name: str, what: str) -> None:
    """`--write-docs [PATH]` (default docs/<doc_name>), and the old `--doc PATH` / `--no-doc` (hidden)."""
    p.add_argument(
        "--write-docs",
        type=Path,
        nargs="?",
        const=True,  # --write-docs without PATH: the repository's docs/<doc_name>
        metavar="PATH",
        help=f"also {what} PATH (default docs/{doc_name}) between its marker comments",
    )
    # Before --write-docs: `--doc PATH` wrote the doc (kept, = --write-docs PATH); `--no-doc` is now the default.
    p.add_argument("--doc", type=Path, dest="write_docs", help=argparse.SUPPRESS)
    p.add_argument("--no-doc", action="store_true", help=argparse.SUPPRESS)


def docs_target(args: argparse.Namespace, doc_name: str, marker: str) -> Path | None:
    """The document `--write-docs` names (None without it), checked to exist and to hold `marker`'s block."""
    if args.write_docs is None:
        return None
    if args.no_doc:
        raise CommandError("--no-doc contradicts --write-docs")
    doc: Path = default_doc(doc_name) if args.write_docs is True else args.write_docs
    if not doc.is_file():
        raise CommandError(f"documentation file {doc} does not exist (give --write-docs PATH)")
    replace_between_markers(doc.read_text(), marker, "", doc)  # fail before the runs, not after
    return doc


def replace_between_markers(text: str, marker: str, body: str, path: Path) -> str:
    """`text` with the lines between `<!-- marker:begin -->` and `<!-- marker:end -->` replaced by `body`."""
    begin, end = f"<!-- {marker}:begin -->", f"<!-- {marker}:end -->"
    i, j = text.find(begin), text.find(end)
    if i < 0 or j < 0 or j < i:
        raise CommandError(f"{path} has no '{begin}' ... '{end}' block; add one where the table belongs")
    return text[: i + len(begin)] + "\n" + body + text[j:]


def write_atomic(path: Path, text: str) -> None:
    """Write `text` to `path` through a temporary file in the same folder (no half-written document)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def results_dir(output: Path | None, name: str) -> Path:
    """The results directory of a table command: `output`, or results/<name>-<date>-<time> (not tracked)."""
    return output if output is not None else Path("results") / time.strftime(f"{name}-%Y%m%d-%H%M%S")
