"""Every shell and Python block of README.md and docs/ is run here, or says in the markdown why it
is not, so that the docs cannot drift from the commands they show.

A block is fenced and names its language: ``sh`` and ``python`` blocks are code, ``text`` is output
or a diagram; an indented code block names none and is refused. An HTML comment on the line right
before a block says how it runs:

- none: in the quick loop;
- ``<!-- slow: why -->``: marked slow (it trains, or flies the simulator, for minutes);
- ``<!-- until Ctrl-C -->``: its one command runs until it prints "Ctrl-C to stop", is then
  interrupted as a user would, and must stop cleanly;
- ``<!-- not run: why -->``: not run; its ``acr`` command lines must still parse.

A block naming ACR_ARDUPILOT_SITL or ACR_PX4_SITL flies that real stack: slow, and skipped where
the variable is unset (failed under ACR_REQUIRE_AUTOPILOTS=1, as in CI).

The blocks of one file run in one folder, in document order: before its own, a test runs (once)
each earlier block of its file that is no slower, so that the quickstart's mission is there for
the replay after it while a quick block never waits for a slow one. The folder holds links to the
checkout's ``mission_configs/`` and ``policies/``, which the docs read as from a checkout, and the
venv's ``acr`` comes first on PATH. Every output folder a block's ``acr`` commands name is checked
against docs/interfaces.md's table of what each command writes, and a block must stop what it
starts.
"""

from __future__ import annotations

import contextlib
import fnmatch
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from markdown_it import MarkdownIt

from helpers import ROOT

#: The docs written by hand: the README, docs/*.md and a README per folder of docs/ (the reports in
#: docs/sweeps/*/ are acr evaluate's output).
DOCS = (
    "README.md",
    *sorted(str(p.relative_to(ROOT)) for pattern in ("*.md", "*/README.md") for p in (ROOT / "docs").glob(pattern)),
)
#: What the docs read from a checkout, linked into the folder the blocks run in.
CHECKOUT_INPUTS = ("mission_configs", "policies")
CODE = ("sh", "python")
STACKS = {"ACR_ARDUPILOT_SITL": "ardupilot", "ACR_PX4_SITL": "px4"}
QUICK, SLOW, REAL = 0, 1, 2  # how long a block takes: a block waits only for earlier ones no slower
TIMEOUT_S = {QUICK: 240, SLOW: 1500, REAL: 1500}
READY = "Ctrl-C to stop"
LEFT_GRACE_S = 20.0
#: How long after saying it runs a command is let run before Ctrl-C, as a user reading the line
#: would (acr sim says "Ctrl-C to stop" just before it starts its world, and a Ctrl-C in between
#: ends it through acr's own handler, exit 130).
CTRL_C_AFTER_S = 2.0
NOTE = re.compile(r"<!--\s*(slow|not run|until Ctrl-C)\s*(?::\s*(.*?))?\s*-->")


@dataclass(frozen=True)
class Block:
    doc: str
    line: int  # of the opening fence, 1-based
    lang: str
    code: str
    note: str | None  # "slow", "not run", "until Ctrl-C" or None
    why: str

    @property
    def id(self) -> str:
        return f"{self.doc}:{self.line}"

    @property
    def stacks(self) -> list[str]:
        return [stack for env, stack in STACKS.items() if env in self.code]

    @property
    def tier(self) -> int:
        return REAL if self.stacks else SLOW if self.note == "slow" else QUICK


def blocks_of(doc: str) -> tuple[list[Block], list[str]]:
    """The code blocks of one markdown file, and its problems (indented blocks, unknown languages,
    notes that are not right before a block)."""
    text = (ROOT / doc).read_text()
    lines = text.splitlines()
    blocks, problems, used = [], [], set()
    for token in MarkdownIt("commonmark").parse(text):
        if token.type not in ("fence", "code_block") or token.map is None:
            continue
        line = token.map[0] + 1
        lang = token.info.strip().split(" ")[0] if token.type == "fence" else ""
        if lang not in (*CODE, "text"):
            problems.append(f"{doc}:{line}: a code block must be fenced with sh, python or text, not {lang!r}")
            continue
        note, why = None, ""
        if line >= 2 and (m := NOTE.fullmatch(lines[line - 2].strip())):
            note, why = m.group(1), m.group(2) or ""
            used.add(line - 1)
        if lang in CODE:
            blocks.append(Block(doc, line, lang, token.content, note, why))
    for k, ln in enumerate(lines, 1):
        if NOTE.search(ln) and k not in used:
            problems.append(f"{doc}:{k}: a note must be the line right before a code block")
    return blocks, problems


PARSED = {doc: blocks_of(doc) for doc in DOCS}
BLOCKS = [b for doc in DOCS for b in PARSED[doc][0]]


def command_lines(code: str) -> list[list[str]]:
    """Each shell command line of a block that runs ``acr``, as argv (continuations joined,
    comments dropped, variables left as written)."""
    out = []
    for line in code.replace("\\\n", " ").splitlines():
        try:
            argv = shlex.split(line, comments=True)
        except ValueError:  # a line of a here-document or a quoted multi-line string
            continue
        if argv and argv[0] == "acr":
            out.append(argv)
    return out


# ---------------------------------------------------------------- what each command writes


def written_table() -> list[tuple[list[list[str]], list[str]]]:
    """docs/interfaces.md's "What each command writes": (each command's words and flags, the file
    patterns)."""
    text = (ROOT / "docs" / "interfaces.md").read_text()
    section = text.split("### What each command writes", 1)[1].split("\n#", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 2 or not cells[0].startswith("`acr "):
            continue
        commands = [c.split()[1:] for c in re.findall(r"`([^`]+)`", cells[0])]
        patterns = [p for p in re.findall(r"`([^`]+)`", cells[1]) if not p.startswith("-")]  # not a flag
        rows.append((commands, patterns))
    return rows


WRITES = written_table()


def output_folder(argv: list[str]) -> tuple[list[str], str] | None:
    """The table's patterns for a command line and the folder it writes into (None: it names none)."""
    for flag in ("--out", "--onnx"):
        if flag in argv[:-1]:
            folder = argv[argv.index(flag) + 1]
            break
    else:
        return None
    rows = [
        (len(c), patterns)
        for commands, patterns in WRITES
        for c in commands
        if argv[1 : 1 + len(words := [w for w in c if not w.startswith("--")])] == words
        and all(w in argv for w in c if w.startswith("--"))
    ]
    assert rows, f"docs/interfaces.md lists nothing that {' '.join(argv[:3])} writes"
    return max(rows, key=lambda row: row[0])[1], folder  # the row that names the most of it


def check_written(block: Block, folder: Path) -> None:
    for argv in command_lines(block.code):
        found = output_folder(argv)
        if found is None:
            continue
        patterns, out = found
        files = sorted(p.name for p in (folder / out).iterdir() if p.is_file())
        unlisted = [f for f in files if not any(fnmatch.fnmatchcase(f, p) for p in patterns)]
        missing = [p for p in patterns if "*" not in p and p not in files]
        assert not unlisted and not missing, (
            f"{block.id}: {' '.join(argv[:3])} wrote {files} into {out}; docs/interfaces.md lists {patterns}"
            f" (not listed: {unlisted}; listed but missing: {missing})"
        )


# ---------------------------------------------------------------- running a block


class Folders:
    """One folder per markdown file, and what ran in it (block id -> None if it passed, or why not)."""

    def __init__(self, factory):
        self.factory = factory
        self.folders: dict[str, Path] = {}
        self.ran: dict[str, str | None] = {}

    def of(self, doc: str) -> Path:
        if doc not in self.folders:
            folder = self.factory.mktemp(re.sub(r"\W", "_", doc))
            for name in CHECKOUT_INPUTS:
                (folder / name).symlink_to(ROOT / name)
            self.folders[doc] = folder
        return self.folders[doc]


@pytest.fixture(scope="session")
def folders(tmp_path_factory):
    return Folders(tmp_path_factory)


def block_env(stack_roots: dict[str, str]) -> dict[str, str]:
    env = dict(os.environ, **stack_roots)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def px4_root(tmp: Path) -> str:
    """ACR_PX4_SITL as the docs take it, a build folder whose bin/px4-* are links to px4; a copy
    that lost its links (as tests/autopilot/sitl.py meets them) is linked again under ``tmp``."""
    from autopilot.sitl import link_px4_bin

    root = Path(os.environ["ACR_PX4_SITL"])
    helpers = [p for p in (root / "bin").glob("px4-*") if not p.name.endswith(".sh")]
    if all(p.is_symlink() for p in helpers):
        return str(root)
    linked = tmp / "px4"
    linked.mkdir()
    link_px4_bin(root, linked / "bin")
    (linked / "etc").symlink_to(root / "etc")
    return str(linked)


def group_outlives(pgid: int, grace_s: float) -> bool:
    """Whether a process of group ``pgid`` still runs after ``grace_s`` (what a block stops on its
    way out takes a moment to exit)."""
    end = time.monotonic() + grace_s
    while True:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return False
        if time.monotonic() > end:
            return True
        time.sleep(0.2)


def run_block(block: Block, folder: Path, stack_roots: dict[str, str]) -> None:
    """Run one block in ``folder``; raise AssertionError with its output if it fails, leaves
    processes behind, or writes what docs/interfaces.md does not list."""
    argv = ["bash", "-e", "-c", block.code] if block.lang == "sh" else [sys.executable, "-c", block.code]
    proc = subprocess.Popen(
        argv,
        cwd=folder,
        env=block_env(stack_roots),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if READY in line:
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    timeout = TIMEOUT_S[block.tier]
    left_behind = False
    try:
        if block.note == "until Ctrl-C":
            assert ready.wait(timeout) or proc.poll() is not None, f"{block.id}: never said {READY!r}"
            time.sleep(CTRL_C_AFTER_S)
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
            rc = proc.wait(30)
        else:
            rc = proc.wait(timeout)
    except subprocess.TimeoutExpired:
        rc = None
    finally:
        left_behind = proc.poll() is not None and group_outlives(proc.pid, LEFT_GRACE_S)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        reader.join(10)
    output = "".join(lines)[-6000:]
    assert rc == 0, f"{block.id}: exit {rc} (None: timed out after {timeout} s)\n{output}"
    assert not left_behind, f"{block.id}: left processes running: a block must stop what it starts\n{output}"
    check_written(block, folder)


def check_not_run(block: Block) -> None:
    """A block not run still shows commands that exist, with flags they take."""
    from acr_flight.cli import build_parser

    for argv in command_lines(block.code):
        try:
            build_parser().parse_args(argv[1:])
        except SystemExit as e:
            raise AssertionError(f"{block.id}: acr does not take {shlex.join(argv)}") from e


def before(block: Block) -> list[Block]:
    """The blocks ``block`` runs after: the earlier ones of its file that are run and no slower,
    none of them flying a real stack (each of those needs only its own stack)."""
    return [
        b
        for b in BLOCKS
        if b.doc == block.doc and b.line < block.line and b.note != "not run" and b.tier <= min(block.tier, SLOW)
    ]


def ensure_ran(block: Block, folders: Folders, stack_roots: dict[str, str]) -> None:
    """Run ``block`` once per session, after ``before(block)``; one of those that failed is
    reported by its own test, and this one runs all the same."""
    for earlier in before(block):
        if earlier.id not in folders.ran:
            with contextlib.suppress(AssertionError):
                ensure_ran(earlier, folders, {})
    if block.id not in folders.ran:
        try:
            run_block(block, folders.of(block.doc), stack_roots)
            folders.ran[block.id] = None
        except AssertionError as e:
            folders.ran[block.id] = str(e)
    if folders.ran[block.id] is not None:
        raise AssertionError(folders.ran[block.id])


def marks(block: Block) -> list:
    if block.note == "not run":
        return []
    if block.tier == REAL:
        return [pytest.mark.slow, pytest.mark.autopilot, pytest.mark.timeout(TIMEOUT_S[REAL] * 2)]
    if block.tier == SLOW:
        return [pytest.mark.slow, pytest.mark.timeout(TIMEOUT_S[SLOW] * 2)]
    return [pytest.mark.timeout(TIMEOUT_S[QUICK] * 3)]


@pytest.mark.parametrize("block", [pytest.param(b, id=b.id, marks=marks(b)) for b in BLOCKS])
def test_doc_block(block: Block, folders: Folders, tmp_path) -> None:
    if block.note == "not run":
        assert block.why, f"{block.id}: a block not run says why"
        check_not_run(block)
        return
    stack_roots = {}
    for stack in block.stacks:
        from autopilot import sitl

        sitl.require(stack)
    if "px4" in block.stacks:
        stack_roots["ACR_PX4_SITL"] = px4_root(tmp_path)
    ensure_ran(block, folders, stack_roots)


@pytest.mark.parametrize("doc", DOCS)
def test_doc_code_blocks_are_fenced_with_their_language_and_notes_sit_on_them(doc: str) -> None:
    assert PARSED[doc][1] == []


def test_every_doc_is_read_and_the_readme_runs_its_quickstart_in_the_quick_loop() -> None:
    assert {"README.md", "docs/interfaces.md", "docs/sweeps/README.md"} <= set(DOCS)
    quickstart = [b for b in BLOCKS if b.doc == "README.md" and "--out runs/quick" in b.code]
    assert [b.tier for b in quickstart] == [QUICK]
    assert all(b.note != "not run" or b.why for b in BLOCKS)
