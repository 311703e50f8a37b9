"""Every example of README.md and docs/*.md runs as written, after the README's quick start.

What a fenced block is, by its info string and its first line (one test per block, named
``page:line`` of the block's first line of content):

- ``python``: run. A page's python blocks run in order in one Python process (one namespace, as
  a reader pastes them into one session), statement by statement. A statement whose last line
  ends in the comment ``# -> VALUE`` must print VALUE: the same text after stripping, or the same
  text with every number equal to the printed one rounded to the digits VALUE shows (``# -> 8.0``
  accepts 8.04 and refuses 8.5; ``# -> 1.4e-08`` accepts 1.43e-08).
- ``sh``, ``bash``, ``console``, ``shell`` whose lines are ``imusim ...`` or
  ``.venv/bin/imusim ...`` (a ``$ `` prompt, ``\\`` continuations and ``#`` comments allowed):
  each line runs, with the installed imusim (``python -m imusim``), and must exit 0, or N when the
  line carries the comment ``# exit: N``. In a ``console`` block only ``$`` lines are commands.
  A shell block none of whose lines starts with imusim is the set-up (the README's quick start
  and test command): ``.ci/run`` runs those itself. Any other line in a command block fails.
- A block whose first line is ``# file: NAME``: written to NAME in the page's folder before the
  blocks after it run (YAML is checked to parse, Python to compile). Any other ``yaml`` block is a
  fragment and must parse; a YAML profile (a mapping with ``vehicle``) must be a file block, so
  that the page runs it.
- A block fenced ``text`` or without an info string is not run (any other info string fails):
  command synopses with uppercase placeholders (``PROFILE``, ``DIR``), output listings, error
  messages. A synopsis line
  (``imusim CMD ...``) is checked instead: every option it names is one that ``imusim CMD --help``
  lists. Indented (unfenced) blocks are formulas and are not read.

The ``file`` blocks of docs/testing.md are pytest files: tests/test_pytest_plugin.py runs them;
here they are written and compiled.

Each page runs in a fresh temporary folder holding a copy of ``outputs/car``, the dataset that
the quick start (``imusim generate --profile car.yaml``) writes; it is generated once per session.
"""

from __future__ import annotations

import io
import json
import os
import re
import select
import shlex
import shutil
import subprocess
import sys
import tokenize
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELLS = {"sh", "bash", "console", "shell"}
IMUSIM = re.compile(r"^(?:\$\s+)?(?:\.venv/bin/)?imusim(?:\s|$)")
FILE = re.compile(r"^#\s*file:\s*(\S+)\s*$")
EXPECT = re.compile(r"^#\s*->\s?(.*)$")
EXIT = re.compile(r"#\s*exit:\s*(\d+)\s*$")
# A block of a slow machine's worst case; the whole page set takes well under a minute of it.
BLOCK_TIMEOUT_S = 600


@dataclass
class Block:
    page: Path
    line: int  # first line of the content, 1-based
    info: str
    text: str
    kind: str = field(init=False)
    filename: str | None = field(init=False, default=None)

    def __post_init__(self):
        first = self.text.split("\n", 1)[0]
        lines = [ln for ln in self.text.splitlines() if ln.strip()]
        if m := FILE.match(first):
            self.kind, self.filename = "file", m.group(1)
        elif self.info == "python":
            self.kind = "python"
        elif self.info in SHELLS:
            self.kind = "commands" if any(IMUSIM.match(ln) for ln in lines) else "setup"
        elif self.info == "yaml":
            self.kind = "yaml"
        elif self.info in ("", "text") and any(IMUSIM.match(ln) for ln in lines):
            self.kind = "synopsis"
        elif self.info in ("", "text"):
            self.kind = "not run"
        else:
            self.kind = "unknown"

    @property
    def id(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def blocks_of(page: Path) -> list[Block]:
    lines = page.read_text(encoding="utf-8").split("\n")
    found, i = [], 0
    while i < len(lines):
        m = re.match(r"^(\s*)(`{3,}|~{3,})\s*([\w+-]*)", lines[i])
        if not m:
            i += 1
            continue
        indent, fence, info = m.groups()
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith(fence):
            j += 1
        body = [ln[len(indent) :] if ln.startswith(indent) else ln for ln in lines[i + 1 : j]]
        found.append(Block(page, i + 2, info.lower(), "\n".join(body)))
        i = j + 1
    return found


ALL = [b for page in PAGES for b in blocks_of(page)]
TESTED = [b for b in ALL if b.kind not in ("setup", "not run")]


# --- expected output -------------------------------------------------------------------------

NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _matches(expected: str, printed: str) -> bool:
    """Whether ``printed`` is ``expected``, each number rounded to the digits ``expected`` shows."""
    expected, printed = expected.strip(), printed.strip()
    if expected == printed:
        return True
    e_nums, p_nums = NUMBER.findall(expected), NUMBER.findall(printed)
    squeeze = lambda s: " ".join(NUMBER.sub("#", s).split())  # noqa: E731
    if len(e_nums) != len(p_nums) or squeeze(expected) != squeeze(printed):
        return False
    for e, p in zip(e_nums, p_nums, strict=True):
        shown = Decimal(e)
        half_unit = Decimal(1).scaleb(shown.as_tuple().exponent) / 2
        if abs(Decimal(p) - shown) > half_unit * (1 + Decimal("1e-9")):
            return False
    return True


def expectations(code: str) -> dict[int, str]:
    """``{line of the block (1-based): expected text}`` of the ``# -> VALUE`` comments."""
    found = {}
    for tok in tokenize.generate_tokens(io.StringIO(code).readline):
        if tok.type == tokenize.COMMENT and (m := EXPECT.match(tok.string)):
            found[tok.start[0]] = m.group(1)
    return found


# --- one Python process per page ---------------------------------------------------------------

WORKER = r"""
import ast, contextlib, io, json, os, sys, traceback
out = os.fdopen(int(sys.argv[1]), "w")
namespace = {"__name__": "__main__"}
for request in sys.stdin:
    req = json.loads(request)
    printed, error = [], None
    try:
        tree = ast.parse("\n" * (req["line"] - 1) + req["code"], req["page"])
    except SyntaxError:
        tree, error = ast.Module([], []), traceback.format_exc()
    for stmt in tree.body:
        buf = io.StringIO()
        try:
            with contextlib.redirect_stdout(buf):
                code = compile(ast.Module([stmt], []), req["page"], "exec")
                exec(code, namespace)
        except BaseException:
            error = traceback.format_exc()
        printed.append([stmt.lineno, stmt.end_lineno, buf.getvalue()])
        if error:
            break
    out.write(json.dumps({"printed": printed, "error": error}) + "\n")
    out.flush()
"""


class PythonSession:
    """A Python process in the page's folder that executes blocks in one namespace."""

    def __init__(self, cwd: Path, log: Path):
        read_fd, write_fd = os.pipe()
        self.log = log
        with open(log, "wb") as stderr:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", WORKER, str(write_fd)],
                cwd=cwd,
                stdin=subprocess.PIPE,
                stdout=stderr,
                stderr=subprocess.STDOUT,
                pass_fds=(write_fd,),
                text=True,
            )
        os.close(write_fd)
        self.results = os.fdopen(read_fd)

    def run(self, block: Block) -> dict:
        request = {"code": block.text, "line": block.line, "page": str(block.page)}
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.results], [], [], BLOCK_TIMEOUT_S)
        line = self.results.readline() if ready else ""
        if not line:
            self.close()
            tail = self.log.read_text(errors="replace")[-4000:]
            return {"printed": [], "error": f"the Python process ended or hung:\n{tail}"}
        return json.loads(line)

    def close(self):
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.results.close()


# --- commands --------------------------------------------------------------------------------


def command_lines(text: str, console: bool = False) -> list[tuple[str, int]]:
    """``(command, expected exit status)`` of each imusim command of a block.

    In a ``console`` block only the lines after a ``$`` prompt are commands (the others are
    their output).
    """
    joined, pending = [], ""
    for raw in text.splitlines():
        if console and not pending and not re.match(r"^\s*\$\s", raw):
            continue
        if raw.rstrip().endswith("\\"):
            pending += raw.rstrip()[:-1] + " "
            continue
        joined.append(pending + raw)
        pending = ""
    found = []
    for line in joined:
        line = re.sub(r"^\s*\$\s+", "", line)
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = EXIT.search(line)
        found.append((line, int(m.group(1)) if m else 0))
    return found


def run_command(line: str, cwd: Path) -> subprocess.CompletedProcess:
    argv = shlex.split(line, comments=True)
    assert IMUSIM.match(line), f"not an imusim command: {line}"
    return subprocess.run(
        [sys.executable, "-m", "imusim", *argv[1:]],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=BLOCK_TIMEOUT_S,
        stdin=subprocess.DEVNULL,
    )


# --- a page's folder and its blocks in order ---------------------------------------------------


class Page:
    def __init__(self, page: Path, root: Path, quick_start: Path):
        self.cwd = root / "work"
        self.cwd.mkdir(parents=True)
        shutil.copytree(quick_start, self.cwd / "outputs" / "car")
        self.blocks = [b for b in TESTED if b.page == page]
        self.done: dict[str, str | None] = {}  # block id -> failure text or None
        self.session = PythonSession(self.cwd, root / "python.log")

    def run_until(self, block: Block) -> tuple[str | None, list[str]]:
        """Run the page's blocks up to ``block``; its failure (or None) and earlier failures."""
        for b in self.blocks:
            if b.id not in self.done:
                try:
                    self.done[b.id] = self._run(b)
                except Exception as exc:  # a block that does not parse, say
                    self.done[b.id] = f"{type(exc).__name__}: {exc}"
            if b is block:
                break
        earlier = [
            f"{i}: {f.splitlines()[-1]}" for i, f in self.done.items() if f and i != block.id
        ]
        return self.done[block.id], earlier

    def _run(self, block: Block) -> str | None:
        if block.kind == "file":
            (self.cwd / block.filename).write_text(block.text + "\n", encoding="utf-8")
            if block.filename.endswith((".yaml", ".yml")):
                yaml.safe_load(block.text)
            elif block.filename.endswith(".py"):
                compile(block.text, block.id, "exec")
            return None
        if block.kind == "yaml":
            data = yaml.safe_load(block.text)
            if isinstance(data, dict) and "vehicle" in data:
                return "a YAML profile must start with '# file: NAME' and be used by the page"
            return None
        if block.kind == "synopsis":
            return check_synopsis(block)
        if block.kind == "unknown":
            return f"unknown fence '{block.info}': fence a block that is not run as text"
        if block.kind == "commands":
            return self._commands(block)
        return self._python(block)

    def _commands(self, block: Block) -> str | None:
        for line, status in command_lines(block.text, console=block.info == "console"):
            r = run_command(line, self.cwd)
            if r.returncode != status:
                return (
                    f"`{line}` exited {r.returncode}, expected {status}\n"
                    f"stdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
                )
        return None

    def _python(self, block: Block) -> str | None:
        result = self.session.run(block)
        if result["error"]:
            return result["error"]
        wanted = expectations(block.text)
        for first, last, printed in result["printed"]:
            for rel in list(wanted):
                if first <= rel + block.line - 1 <= last:
                    expected = wanted.pop(rel)
                    if not _matches(expected, printed):
                        return (
                            f"line {rel + block.line - 1} printed {printed.strip()!r}, "
                            f"the page says {expected!r}"
                        )
        if wanted:
            return f"no statement ends on the lines {sorted(wanted)} that carry '# ->'"
        return None


_HELP: dict[str, set[str]] = {}


def check_synopsis(block: Block) -> str | None:
    """Every option a synopsis names is one the command's --help lists."""
    problems = []
    for line in block.text.splitlines():
        if not IMUSIM.match(line):
            continue
        words = line.split()
        command = words[1]
        if command not in _HELP:
            r = subprocess.run(
                [sys.executable, "-m", "imusim", command, "--help"],
                capture_output=True,
                text=True,
                timeout=120,
            )
            if r.returncode != 0:
                problems.append(f"imusim {command} --help exited {r.returncode}")
                continue
            _HELP[command] = set(re.findall(r"(?<![\w-])(--?[a-z][\w-]*)", r.stdout))
        options = set()
        for opt in re.findall(r"(?<![\w-])(--?(?:\[no-\])?[a-z][\w-]*)", line):
            options |= {opt.replace("[no-]", ""), opt.replace("[no-]", "no-")}
        missing = sorted(o for o in options if o not in _HELP[command])
        if missing:
            problems.append(f"{line.strip()}: imusim {command} --help has no {', '.join(missing)}")
    return "\n".join(problems) or None


@pytest.fixture(scope="session")
def quick_start(tmp_path_factory) -> Path:
    """``outputs/car`` as the README's quick start writes it, once per session."""
    cwd = tmp_path_factory.mktemp("quick-start")
    r = run_command("imusim generate --profile car.yaml --quiet", cwd)
    assert r.returncode == 0, r.stderr
    return cwd / "outputs" / "car"


@pytest.fixture(scope="session")
def pages(tmp_path_factory, quick_start):
    opened: dict[Path, Page] = {}

    def page(p: Path) -> Page:
        if p not in opened:
            root = tmp_path_factory.mktemp(p.stem)
            opened[p] = Page(p, root, quick_start)
        return opened[p]

    yield page
    for p in opened.values():
        p.session.close()


@pytest.mark.parametrize("block", TESTED, ids=[b.id for b in TESTED])
def test_doc_block(block, pages):
    failure, earlier = pages(block.page).run_until(block)
    if failure:
        note = f"\n(earlier blocks of the page failed: {'; '.join(earlier)})" if earlier else ""
        pytest.fail(f"{block.id} ({block.kind}):\n{failure}{note}", pytrace=False)


def test_every_page_is_covered():
    """The harness finds the blocks of every page, and no tested block is of an unknown kind."""
    assert {b.page for b in TESTED} >= {ROOT / "README.md", ROOT / "docs" / "api.md"}
    assert {b.kind for b in TESTED} <= {"python", "commands", "file", "yaml", "synopsis"}
    assert [b.id for b in ALL if b.kind == "unknown"] == []


@pytest.mark.parametrize(
    ("expected", "printed", "same"),
    [
        ("8.0", "8.0", True),
        ("8.0", "8.04", True),
        ("8.0", "8.5", False),
        ("1.4e-08", "1.43e-08", True),
        ("1.4e-08", "1.5e-08", False),
        ("['truth', 'imu']", "['truth', 'imu']", True),
        ("['truth', 'imu']", "['truth']", False),
        ("0 days 00:00:00.010000", "0 days 00:00:00.010000", True),
    ],
)
def test_expected_output_rule(expected, printed, same):
    """The rounding rule of ``# -> VALUE``, on values worked out by hand."""
    assert _matches(expected, printed) is same


def test_command_lines_read_prompts_continuations_and_exit_statuses():
    """What a command block runs, on a block written for the purpose."""
    text = (
        "$ imusim generate -p car --duration 10 \\\n"
        "    --seed 3\n"
        "# a comment line\n"
        "imusim verify outputs/car   # exit: 1\n"
    )
    assert [(shlex.split(c, comments=True), status) for c, status in command_lines(text)] == [
        (["imusim", "generate", "-p", "car", "--duration", "10", "--seed", "3"], 0),
        (["imusim", "verify", "outputs/car"], 1),
    ]
    console = "$ imusim profiles\ncar  car  1045 s\n$ .venv/bin/imusim verify outputs/car\n"
    assert command_lines(console, console=True) == [
        ("imusim profiles", 0),
        (".venv/bin/imusim verify outputs/car", 0),
    ]


def test_load_profile_takes_a_shipped_name_and_an_existing_path_first(tmp_path, monkeypatch):
    """As the command line resolves ``--profile``: a file that exists wins over the name."""
    from imusim.profile import load_profile
    from imusim.profile.shipped import FOLDER

    shipped = yaml.safe_load((FOLDER / "car.yaml").read_text(encoding="utf-8"))
    monkeypatch.chdir(tmp_path)
    by_name = load_profile("car")
    assert by_name.name == "car" and len(by_name.segments) == len(shipped["segments"])
    assert load_profile("car.yaml").resolved() == by_name.resolved()
    (tmp_path / "car.yaml").write_text(
        "vehicle: static\nimu_rate_hz: 50\ninitial: {lat_deg: 1, lon_deg: 2, alt_m: 3}\n"
        "segments:\n  - hold: {duration_s: 2}\n",
        encoding="utf-8",
    )
    local = load_profile("car.yaml")
    assert local.vehicle == "static" and local.imu_rate_hz == 50
