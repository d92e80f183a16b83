"""Docs as tests: every command block of README.md and docs/*.md runs as written and does what the text says.

Convention (docs/architecture.md "Documentation blocks"): a fenced block tagged `bash`, `sh` or `console` is a
command block and runs here; a `python` block is a complete example script and runs here too; synopses,
output samples, equations and API sketches are tagged `text` (or `yaml`, ...). An untagged fence is an error.
An HTML comment on the line(s) right above a block's fence steers it:

  <!-- docs-test: needs ros2 -->            skipped only when the tool `ros2` is not on PATH
  <!-- docs-test: max-duration 20 -->      run with EHA_MAX_DURATION_S=20 instead of the default cap
  <!-- docs-test: long-running 8 -->       the block starts a node that runs until stopped: it passes when
                                           it is still up (no error exit) after 8 s, and is then stopped

How a block runs: in its own `bash -e` (python: the venv's python) in a fresh temporary directory that looks
like a clean clone after `./scripts/setup.sh`: every top-level entry of the repository is a symlink into it
(the code, config/, docs/, scripts/, .venv), except the output places (`bags/` is a new empty directory;
`run.csv`, `results/`, `campaigns/` land in the temporary directory), so nothing the block writes reaches
the tree. The environment is that of an activated venv, on a random ROS_DOMAIN_ID with localhost
discovery, and EHA_MAX_DURATION_S (eha_bringup.duration_cap) caps every run duration so the commands do
what they say, only shorter. The block runs in its own process group, killed at the end (blocks start
nodes with `&`). One test id per block (file:line), so a broken block names itself.

Expected effects checked beyond the exit code: every `eha record -o DIR` leaves a bag with messages, every
`-o FILE` of `eha sim` a non-empty file, `eha faults` / `eha compare-controllers` their table.md and
rows.json, `eha experiments` / `run_experiments.sh` a bags/experiments-*/ folder with experiments.json and
report/summary.json.

The README's `./scripts/test.sh` line runs as `./scripts/test.sh --collect-only -q test/test_docs_commands.py`:
the script passes its arguments to pytest, so this runs its set-up, ruff, format check and mypy for real and
starts pytest on this file without running it (running the suite here would recurse into this test; the whole
suite is what CI runs through the same script, `.ci/run`, so collecting all of it again would only cost time).
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
DOC_FILES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
COMMAND_TAGS = frozenset({"bash", "sh", "console"})
PYTHON_TAGS = frozenset({"python"})
DEFAULT_MAX_DURATION_S = 8.0  # the shortened catalogue (`eha faults --duration 8 --onset 5`) fits
BLOCK_TIMEOUT_S = 480.0
# Lines run differently from how they are written, and why (see the module docstring).
SUBSTITUTIONS: dict[str, str] = {"./scripts/test.sh": "./scripts/test.sh --collect-only -q test/test_docs_commands.py"}
# Places a block writes to: fresh in the temporary directory, never links into the repository.
OUTPUT_ENTRIES = frozenset({"bags", "results", "campaigns", "log", "build", "install"})

_FENCE = re.compile(r"^(\s*)```(.*)$")
_DIRECTIVE = re.compile(r"^\s*<!--\s*docs-test:\s*(.*?)\s*-->\s*$")


@dataclass(frozen=True)
class Block:
    path: Path
    line: int  # 1-based line of the opening fence
    tag: str
    text: str
    directives: tuple[str, ...] = field(default=())

    @property
    def id(self) -> str:
        try:
            rel = self.path.relative_to(REPO)
        except ValueError:
            rel = Path(self.path.name)
        return f"{rel}:{self.line}"

    @property
    def runnable(self) -> bool:
        return self.tag in COMMAND_TAGS or self.tag in PYTHON_TAGS

    def directive(self, name: str) -> list[str]:
        """The arguments of each `docs-test: NAME ARGS` directive of this block."""
        out = []
        for d in self.directives:
            word, _, rest = d.partition(" ")
            if word == name:
                out.append(rest.strip())
        return out


def extract_blocks(path: Path) -> list[Block]:
    """Every fenced block of a Markdown file, with its tag and the docs-test directives right above it."""
    lines = path.read_text().split("\n")
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, tag = m.group(1), m.group(2).strip()
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith("```"):
            j += 1
        if j == len(lines):
            raise ValueError(f"{path}:{i + 1}: fence never closed")
        body = [ln[len(indent) :] if ln.startswith(indent) else ln for ln in lines[i + 1 : j]]
        directives = []
        k = i - 1
        while k >= 0 and (d := _DIRECTIVE.match(lines[k])):
            directives.insert(0, d.group(1))
            k -= 1
        blocks.append(Block(path, i + 1, tag, "\n".join(body) + "\n", tuple(directives)))
        i = j + 1
    return blocks


def all_blocks() -> list[Block]:
    return [b for p in DOC_FILES for b in extract_blocks(p)]


def runnable_blocks() -> list[Block]:
    return [b for b in all_blocks() if b.runnable]


def _setup_stamp(root: Path) -> str:
    """The hash scripts/setup.sh compares with .venv/.eha-installed (same files, same order)."""
    parts = [root / "requirements.txt", root / "requirements-lock.txt"]
    for pattern in ("src/*/setup.py", "src/*/setup.cfg", "src/*/package.xml"):
        parts += sorted(root.glob(pattern))
    return hashlib.sha256(b"".join(p.read_bytes() for p in parts if p.is_file())).hexdigest()[:16]


def ensure_set_up() -> None:
    """Run ./scripts/setup.sh in the repository when the venv is not up to date, so that a block's own
    set-up (in the temporary directory, whose .venv is the repository's) never re-installs the packages
    from the temporary paths."""
    stamp = REPO / ".venv" / ".eha-installed"
    if not stamp.is_file() or stamp.read_text().strip() != _setup_stamp(REPO):
        subprocess.run([str(REPO / "scripts" / "setup.sh")], cwd=REPO, check=True)


def make_workspace(tmp: Path, repo: Path = REPO) -> Path:
    """A directory that looks like a clean clone after set-up, with its own output places."""
    ws = tmp / "clone"
    ws.mkdir(parents=True)
    for entry in sorted(repo.iterdir()):
        if entry.name in OUTPUT_ENTRIES or entry.name in {".git", ".pytest_cache", ".mypy_cache", ".ruff_cache"}:
            continue
        (ws / entry.name).symlink_to(entry)
    (ws / "bags").mkdir()
    return ws


def block_env(max_duration: float, domain: int | None = None) -> dict[str, str]:
    env = dict(os.environ)
    venv = REPO / ".venv"
    env["VIRTUAL_ENV"] = str(venv)
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 90) if domain is None else domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(REPO / "config" / "dds" / "fastdds_eha.xml")
    env["EHA_MAX_DURATION_S"] = f"{max_duration:g}"
    env.pop("PYTHONPATH", None)
    return env


def script_of(block: Block) -> str:
    """The block's text as it runs (SUBSTITUTIONS applied to whole commands at the start of a line)."""
    out = []
    for line in block.text.split("\n"):
        ln = line
        stripped = ln.lstrip()
        for written, run in SUBSTITUTIONS.items():
            if stripped.startswith(written) and (len(stripped) == len(written) or stripped[len(written)] in " \t#"):
                ln = ln[: len(ln) - len(stripped)] + run + stripped[len(written) :]
        out.append(ln)
    return "\n".join(out)


@dataclass
class BlockResult:
    returncode: int
    output: str
    workspace: Path


def run_block(block: Block, tmp: Path, timeout_s: float = BLOCK_TIMEOUT_S) -> BlockResult:
    """Run one block in a fresh workspace under `tmp`; its whole process group is ended afterwards."""
    ws = make_workspace(tmp)
    tmp = ws.parent
    cap = float((block.directive("max-duration") or [DEFAULT_MAX_DURATION_S])[-1])
    if block.tag in PYTHON_TAGS:
        script = tmp / "block.py"
        script.write_text(block.text)
        cmd = [str(REPO / ".venv" / "bin" / "python"), str(script)]
    else:
        script = tmp / "block.sh"
        script.write_text(script_of(block))
        cmd = ["bash", "-e", str(script)]
    log = tmp / "block.log"
    up_for = block.directive("long-running")
    with log.open("wb") as out:
        proc = subprocess.Popen(
            cmd, cwd=ws, env=block_env(cap), stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
        try:
            if up_for:
                try:
                    rc = proc.wait(timeout=float(up_for[-1]))  # exited early: its exit code counts
                    if rc == 0:
                        rc = -998
                except subprocess.TimeoutExpired:
                    rc = 0  # still up, as a node should be
            else:
                rc = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            rc = -999
        finally:
            _end_group(proc.pid)
    text = log.read_text(errors="replace")
    if rc == -999:
        text += f"\n[docs-test] timed out after {timeout_s:g} s"
    if rc == -998:
        text += f"\n[docs-test] a long-running block ended within {up_for[-1]} s"
    return BlockResult(rc, text, ws)


def _end_group(pgid: int) -> None:
    """SIGINT the block's process group (nodes started with `&` shut down cleanly), then SIGKILL."""
    for sig, grace in ((signal.SIGINT, 5.0), (signal.SIGKILL, 2.0)):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline:
            try:
                os.killpg(pgid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def _bag_message_counts(bag: Path) -> dict[str, int]:
    info = (yaml.safe_load((bag / "metadata.yaml").read_text()) or {})["rosbag2_bagfile_information"]
    return {str(t["topic_metadata"]["name"]): int(t["message_count"]) for t in info["topics_with_message_count"]}


def expected_effects(block: Block, ws: Path) -> list[str]:
    """What the block's text says it leaves behind and is missing (empty: all there)."""
    problems = []
    for ln in block.text.split("\n"):
        words = ln.split("#", 1)[0].split()
        if len(words) < 2 or words[0] != "eha":
            continue
        out = next((words[i + 1] for i, w in enumerate(words[:-1]) if w in ("-o", "--output")), None)
        if words[1] == "record" and out is not None:
            bag = ws / out
            if not (bag / "metadata.yaml").is_file():
                problems.append(f"`{ln.strip()}` left no bag at {out}")
            elif sum(_bag_message_counts(bag).values()) == 0:
                problems.append(f"`{ln.strip()}`: the bag {out} holds no message")
        elif words[1] in ("faults", "compare-controllers"):
            where = ws / out if out is not None else None
            found = [where] if where is not None else sorted((ws / "results").glob(f"{words[1]}-*"))
            if not found or not all((d / "table.md").is_file() and (d / "rows.json").is_file() for d in found):
                problems.append(f"`{ln.strip()}` left no table.md / rows.json in {out or 'results/'}")
        elif words[1] == "sim" and out is not None:
            f = ws / out
            if not f.is_file() or f.stat().st_size == 0:
                problems.append(f"`{ln.strip()}` left no file {out}")
    if re.search(r"(^|\s)(\./scripts/run_experiments\.sh|eha experiments)(\s|$)", block.text, re.M):
        runs = sorted((ws / "bags").glob("experiments-*"))
        if not runs:
            problems.append("no bags/experiments-*/ folder")
        else:
            for name in ("experiments.json", "report/summary.json"):
                if not (runs[-1] / name).is_file():
                    problems.append(f"no {runs[-1].name}/{name}")
            if (runs[-1] / "experiments.json").is_file():
                data = json.loads((runs[-1] / "experiments.json").read_text())
                if not data.get("runs"):
                    problems.append("experiments.json lists no run")
    return problems


def _skip_reason(block: Block) -> str | None:
    for tool in block.directive("needs"):
        if shutil.which(tool) is None:
            return f"needs `{tool}` (not on PATH here; runs on a full ROS 2 install)"
    return None


# Blocks that fail today because of an open item of issue 26: (doc file, a line of the block, the item).
# Strict xfail, so each flips to a failure (and is removed here) once the item is fixed.
KNOWN_OPEN: tuple[tuple[str, str, str], ...] = ()


def _known_open(block: Block) -> str | None:
    for doc, line, reason in KNOWN_OPEN:
        if block.id.startswith(doc + ":") and line in block.text:
            return reason
    return None


def _params() -> list[object]:
    out: list[object] = []
    for b in runnable_blocks():
        marks: list[pytest.MarkDecorator] = []
        reason = _skip_reason(b)
        if reason:
            marks.append(pytest.mark.skip(reason=reason))
        known = _known_open(b)
        if known is not None:
            marks.append(pytest.mark.xfail(strict=True, reason=known))
        out.append(pytest.param(b, id=b.id, marks=marks))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("block", _params())
def test_documented_block_runs(block: Block, tmp_path: Path) -> None:
    ensure_set_up()
    res = run_block(block, tmp_path)
    key = [ln for ln in res.output.split("\n") if re.search(r"\b(FAIL|error|Error|checks:|Traceback)", ln)]
    tail = "\n".join(key[:40]) + "\n...\n" + res.output[-6000:]
    assert res.returncode == 0, f"{block.id} exited {res.returncode}:\n{tail}"
    problems = expected_effects(block, res.workspace)
    assert not problems, f"{block.id}: " + "; ".join(problems) + f"\n{tail}"


# ---- the harness itself ----


def test_every_fence_is_tagged() -> None:
    """No untagged fence: a reader (and this test) must know whether a block is a command."""
    untagged = [b.id for b in all_blocks() if not b.tag]
    assert not untagged, f"fenced blocks without a tag (use bash/sh/console, python, text, yaml): {untagged}"


def test_extractor_finds_the_readme_blocks() -> None:
    readme = [b for b in extract_blocks(REPO / "README.md") if b.tag in COMMAND_TAGS]
    texts = [b.text for b in readme]
    assert any("./scripts/run_experiments.sh" in t and "./scripts/test.sh" in t for t in texts), texts
    assert any("plant_sim" in t and "eha record -o bags/manual" in t for t in texts), texts
    ids = {b.id for b in runnable_blocks()}
    assert all(b.id in ids for b in readme)
    lines = (REPO / "README.md").read_text().split("\n")
    for b in readme:  # ids point at the opening fence
        assert lines[b.line - 1].startswith("```bash")


def test_extractor_reads_tags_directives_and_indented_fences(tmp_path: Path) -> None:
    md = tmp_path / "x.md"
    md.write_text(
        "text\n\n<!-- docs-test: needs ros2 -->\n<!-- docs-test: max-duration 20 -->\n```bash\nros2 --help\n```\n"
        "\n- item\n\n  ```python\n  print(1)\n  ```\n\n```text\neha SYNOPSIS\n```\n"
    )
    b = extract_blocks(md)
    assert [(x.line, x.tag) for x in b] == [(5, "bash"), (11, "python"), (15, "text")]
    assert b[0].directive("needs") == ["ros2"] and b[0].directive("max-duration") == ["20"]
    assert b[0].text == "ros2 --help\n" and b[1].text == "print(1)\n" and not b[1].directives
    assert [x.runnable for x in b] == [True, True, False]


def test_a_failing_block_fails(tmp_path: Path) -> None:
    """The harness is not a test that cannot fail: a block with a failing command exits non-zero."""
    md = tmp_path / "broken.md"
    md.write_text("```bash\ntrue\nfalse\necho never\n```\n\n```bash\necho ok > here.txt\n```\n")
    bad, good = extract_blocks(md)
    res = run_block(bad, tmp_path / "bad")
    assert res.returncode != 0 and "never" not in res.output
    res = run_block(good, tmp_path / "good")
    assert res.returncode == 0 and (res.workspace / "here.txt").read_text() == "ok\n"
    assert not (REPO / "here.txt").exists()  # outputs stay in the workspace


def test_background_nodes_are_ended(tmp_path: Path) -> None:
    """A block that leaves a process running (`&`) does not outlive its test."""
    md = tmp_path / "bg.md"
    md.write_text("```bash\nsleep 300 &\necho $! > pid\n```\n")
    (block,) = extract_blocks(md)
    res = run_block(block, tmp_path / "w")
    assert res.returncode == 0
    pid = int((res.workspace / "pid").read_text())
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_long_running_block_must_stay_up(tmp_path: Path) -> None:
    md = tmp_path / "node.md"
    md.write_text(
        "<!-- docs-test: long-running 2 -->\n```bash\nsleep 60\n```\n\n"
        "<!-- docs-test: long-running 5 -->\n```bash\nexit 2\n```\n"
    )
    up, down = extract_blocks(md)
    assert run_block(up, tmp_path / "up").returncode == 0
    assert run_block(down, tmp_path / "down").returncode == 2


def test_expected_effects_name_a_missing_bag(tmp_path: Path) -> None:
    md = tmp_path / "rec.md"
    md.write_text("```bash\neha record -o bags/none --duration 1\neha sim --voltage 1 -o out.csv\n```\n")
    (block,) = extract_blocks(md)
    ws = make_workspace(tmp_path)
    problems = expected_effects(block, ws)
    assert len(problems) == 2 and "bags/none" in problems[0] and "out.csv" in problems[1]


def test_substitution_only_of_the_whole_command() -> None:
    b = Block(Path("x.md"), 1, "bash", "./scripts/test.sh                 # all\n./scripts/test.sh.bak\n")
    run = SUBSTITUTIONS["./scripts/test.sh"]
    assert script_of(b).split("\n")[:2] == [f"{run}                 # all", "./scripts/test.sh.bak"]


def test_duration_cap_shortens_a_documented_command(tmp_path: Path) -> None:
    """EHA_MAX_DURATION_S: `eha sim --duration 5` writes 2 s of samples and says it was shortened."""
    env = block_env(2.0)
    out = subprocess.run(
        ["eha", "sim", "--voltage", "2.0", "--duration", "5", "-o", "run.csv"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    rows = (tmp_path / "run.csv").read_text().strip().split("\n")
    assert len(rows) == 1 + 2000  # header + 2 s at 1 kHz (5 s would be 5000)
    assert "shortened: --duration 2 s (was 5 s" in out.stderr
    env["EHA_MAX_DURATION_S"] = "soon"
    bad = subprocess.run(
        ["eha", "sim", "--voltage", "1", "-o", "x.csv"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2 and "EHA_MAX_DURATION_S='soon' is not a number" in bad.stderr
