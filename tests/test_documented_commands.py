"""Every command the docs show works verbatim: the code blocks of README.md and docs/*.md, extracted and run.

The convention (docs/contributing.md, "Code blocks in the docs are tested"):

* a ```python block runs as a script in a fresh interpreter, in an empty temporary directory;
* a ```bash block runs with ``bash -e -o pipefail`` in a fresh copy of the checkout, in a new virtual
  environment that sees this one's packages (so ``pip install -e .`` installs the copy, not this tree), with
  that environment's ``bin`` first on ``PATH``; a block whose every command line appears verbatim in
  ``.ci/run`` is left to CI, which runs it there;
* ``<!-- not run: reason -->`` on the line before the fence (blank lines between allowed) keeps a block from
  running; the reason says why ("needs a GPU", "downloads model weights", ...);
* every fence names its language; other languages (``text``, ``json``, ``toml``, ...) are shown, never run.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
CI_SCRIPT = REPO / ".ci" / "run"
PYTHON = {"python", "py", "python3"}
SHELL = {"bash", "sh", "shell"}
#: set inside the bash-block sandbox: a documented command that runs the test suite does not recurse into here
SANDBOX_ENV = "IFG_WARP_DOCUMENTED_COMMAND"
BLOCK_TIMEOUT_S = 600  # [s] a documented command that runs in CI stays short; mark longer ones not run

_FENCE = re.compile(r"^ {0,3}(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`]*?)\s*$")
_MARKER = re.compile(r"^\s*<!--\s*not run\b\s*:?\s*(?P<reason>.*?)\s*-->\s*$")


@dataclass(frozen=True)
class Block:
    """One fenced code block of a markdown file."""

    file: str  # path relative to the repository (or the name given)
    line: int  # 1-based line of the opening fence
    lang: str  # first word of the info string ("" when none)
    code: str
    not_run: str | None  # the marker's reason ("" for a marker without one), None when unmarked

    @property
    def id(self) -> str:
        return f"{self.file}:{self.line}"


def code_blocks(text: str, name: str) -> list[Block]:
    """The fenced code blocks of markdown ``text`` with their language and ``<!-- not run: ... -->`` marker.

    A fence is 3+ backticks or tildes (indented at most 3 spaces); it closes at a line of the same character at
    least as long. The marker is the nearest non-blank line before the opening fence.
    """
    lines = text.splitlines()
    out, i = [], 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, start = m["fence"], i
        close = re.compile(rf"^ {{0,3}}{re.escape(fence[0])}{{{len(fence)},}}\s*$")
        j = i + 1
        while j < len(lines) and not close.match(lines[j]):
            j += 1
        k = start - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        mk = _MARKER.match(lines[k]) if k >= 0 else None
        out.append(Block(name, start + 1, (m["info"].split() or [""])[0].lower(), "\n".join(lines[start + 1:j]) + "\n",
                         None if mk is None else mk["reason"]))
        i = j + 1
    return out


def command_lines(code: str) -> list[str]:
    """The command lines of a shell block: comments and blank lines dropped, continuation lines joined."""
    joined = re.sub(r"\s*\\\n\s*", " ", code)
    return [s for s in (ln.strip() for ln in joined.splitlines()) if s and not s.startswith("#")]


def run_by_ci(code: str, ci_script: str) -> bool:
    """Whether every command line of the shell block is a line of the CI script, verbatim (the CI line may add
    ``|| exit 1``, which makes a failure anywhere in a ``&&`` chain stop the script)."""
    cmds = command_lines(code)
    ci = {_without_exit(ln.strip()) for ln in ci_script.splitlines()}
    return bool(cmds) and all(c in ci for c in cmds)


def _without_exit(line: str) -> str:
    return re.sub(r"\s*\|\|\s*exit(\s+\d+)?$", "", line)


def _all_blocks() -> list[Block]:
    return [b for p in DOCS for b in code_blocks(p.read_text(), str(p.relative_to(REPO)))]


BLOCKS = _all_blocks()


# ---------------------------------------------------------------------------------------------------------------------
# the extractor, on a sample with every case


SAMPLE = textwrap.dedent('''\
    # Title

    ```python
    print("runs")
    ```

    <!-- not run: needs a GPU -->
    ```python
    x = 1  # cuda:0
    ```

    <!-- not run: downloads model weights -->

    ```bash
    pip install something
    ```

    ````markdown
    ```python
    inner = "not a block of its own"
    ```
    ````

    <!-- a comment that is not a marker -->
    ~~~sh
    cmake -S . -B build \\
      -DOPTION=1   # configure
    # a comment line
    ~~~

    ```
    no language
    ```

    <!-- not run -->
    ```text
    shown only
    ```
    ''')


def test_extractor_finds_blocks_languages_and_markers():
    blocks = code_blocks(SAMPLE, "sample.md")
    got = [(b.line, b.lang, b.not_run) for b in blocks]
    assert got == [(3, "python", None), (8, "python", "needs a GPU"), (14, "bash", "downloads model weights"),
                   (18, "markdown", None), (25, "sh", None), (31, "", None), (36, "text", "")], got
    assert blocks[0].code == 'print("runs")\n'
    assert blocks[3].code == '```python\ninner = "not a block of its own"\n```\n'  # nested fence stays inside
    assert command_lines(blocks[4].code) == ["cmake -S . -B build -DOPTION=1   # configure"]
    assert blocks[1].id == "sample.md:8"


def test_ci_detection_needs_every_command_verbatim():
    ci = ("set -e\n# the README's command:\npython3 -m venv .venv && pip install -e . && python -m pytest -q\n"
          "ifg-warp demo || exit 1\nifg-warp demo --object mug\n")
    assert run_by_ci("python3 -m venv .venv && pip install -e . && python -m pytest -q\n", ci)
    assert run_by_ci("# comment\nifg-warp demo\n\n", ci)
    assert not run_by_ci("python3 -m venv .venv && pip install -e . && python -m pytest -q -x\n", ci)  # changed
    assert not run_by_ci("ifg-warp demo\ncmake --build build\n", ci)  # one line is not in CI
    assert not run_by_ci("# only a comment\n", ci)
    assert not run_by_ci("ifg-warp demo --object\n", ci) and not run_by_ci("demo\n", ci)  # whole lines only


def test_python_sample_runs_and_a_failing_one_fails(tmp_path):
    ok = code_blocks(SAMPLE, "sample.md")[0]
    assert _run_python(ok, tmp_path).returncode == 0
    bad = Block("sample.md", 1, "python", "import ifg_warp\nraise SystemExit('documented example failed')\n", None)
    r = _run_python(bad, tmp_path)
    assert r.returncode != 0 and "documented example failed" in r.stderr


def test_a_block_past_its_time_is_stopped_with_its_children(tmp_path, monkeypatch):
    import time

    monkeypatch.setattr(sys.modules[__name__], "BLOCK_TIMEOUT_S", 2)
    code = ("import subprocess, sys, time\n"
            "child = subprocess.Popen(['sleep', '60'])\n"
            "open('child.pid', 'w').write(str(child.pid))\n"
            "print('started', flush=True)\n"
            "time.sleep(60)\n")
    with pytest.raises(pytest.fail.Exception, match=r"ran past 2 s(.|\n)*started"):
        _run_python(Block("sample.md", 1, "python", code, None), tmp_path)
    pid = int((tmp_path / "child.pid").read_text())
    status = Path(f"/proc/{pid}/status")
    for _ in range(50):  # the orphaned child is killed with its group: gone, or a zombie nobody has reaped yet
        try:
            os.kill(pid, 0)
            if status.is_file() and re.search(r"^State:\s+Z", status.read_text(), re.M):
                break
        except (ProcessLookupError, FileNotFoundError):
            break
        time.sleep(0.1)
    else:
        pytest.fail(f"the block's child process {pid} outlived the block")


# ---------------------------------------------------------------------------------------------------------------------
# the docs themselves


def test_ci_runs_readme_commands_verbatim():
    """Each command of .ci/run (other than its set-up: set, cd, export) is a command line of a README block."""
    readme = {c for b in BLOCKS if b.file == "README.md" and b.lang in SHELL for c in command_lines(b.code)}
    setup = ("set ", "cd ", "export ")
    cmds = [c for c in command_lines(CI_SCRIPT.read_text()) if not c.startswith(setup)]
    assert cmds, "no command in .ci/run"
    for c in cmds:
        assert _without_exit(c) in readme, f".ci/run runs {c!r}, which is no command of README.md"


def test_docs_have_code_blocks():
    assert any(b.lang in PYTHON for b in BLOCKS) and any(b.lang in SHELL for b in BLOCKS), [b.id for b in BLOCKS]


@pytest.mark.parametrize("block", BLOCKS, ids=lambda b: b.id)
def test_block_follows_the_convention(block):
    assert block.lang, f"{block.id}: the fence names no language (```python, ```bash, ```text ...)"
    assert block.not_run is None or block.not_run, \
        f"{block.id}: the marker gives no reason; write <!-- not run: why (e.g. needs a GPU) -->"


@pytest.mark.parametrize("block", [b for b in BLOCKS if b.not_run is not None and b.lang in PYTHON | SHELL],
                         ids=lambda b: b.id)
def test_block_not_run_still_parses(block):
    """A block marked not run (it needs a GPU, installs packages, takes minutes) is at least valid code: Python
    that compiles, a shell script that ``bash -n`` accepts."""
    if block.lang in PYTHON:
        compile(block.code, block.id, "exec")
    else:
        r = subprocess.run(["bash", "-n", "-c", block.code], capture_output=True, text=True, timeout=30)
        assert r.returncode == 0, f"{block.id} is not valid shell:\n{block.code}\n{r.stderr}"


def _run(cmd: list[str], block: Block, **kw) -> subprocess.CompletedProcess:
    """Run a block's command in its own process group; past ``BLOCK_TIMEOUT_S`` the whole group is killed (the
    block's children too: a build, ctest, pytest) and the test fails with the output so far."""
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                          **kw) as p:
        try:
            out, err = p.communicate(timeout=BLOCK_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            out, err = p.communicate()
            pytest.fail(f"{block.id} ran past {BLOCK_TIMEOUT_S} s (documented commands that CI runs stay short; "
                        f"mark longer ones <!-- not run: reason -->):\n{block.code}\n{out[-3000:]}\n{err[-3000:]}")
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)


def _run_python(block: Block, cwd: Path) -> subprocess.CompletedProcess:
    script = cwd / "documented_block.py"
    script.write_text(block.code)
    return _run([sys.executable, str(script)], block, cwd=cwd)


@pytest.mark.slow
@pytest.mark.parametrize("block", [b for b in BLOCKS if b.lang in PYTHON and b.not_run is None], ids=lambda b: b.id)
def test_python_block_runs(block, tmp_path):
    r = _run_python(block, tmp_path)
    assert r.returncode == 0, f"{block.id} failed (exit {r.returncode}):\n{block.code}\n{r.stdout[-3000:]}\n{r.stderr[-6000:]}"


def _sandbox(root: Path) -> tuple[Path, dict]:
    """A fresh copy of the checkout (tracked and untracked, not ignored, files) and a virtual environment over
    this interpreter's packages; returns the copy and the environment variables of a shell inside it."""
    src = root / "checkout"
    try:
        files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=REPO, check=True,
                               capture_output=True, text=True).stdout.split("\0")
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (an unpacked source tree)
        shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".git", ".venv", "build", ".cache", "outputs",
                                                                 "*.egg-info", "__pycache__", "aot"))
    else:
        for f in filter(None, files):
            if (REPO / f).is_file():
                (src / f).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(REPO / f, src / f)
    venv = root / "venv"
    # without its own pip / setuptools: the ones of this environment (through the .pth below) run in it
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, capture_output=True,
                   timeout=300)
    pip = venv / "bin" / "pip"  # `pip` in a block installs into the new environment, like the README's venv's pip
    pip.write_text(f'#!/bin/sh\nexec "{venv / "bin" / "python"}" -m pip "$@"\n')
    pip.chmod(0o755)
    site = subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # this environment's packages (ifg_warp included, as after the README's install step), after the new
    # environment's own: a block's `pip install -e .` installs the copy there, and that copy is what imports
    outer = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    (Path(site) / "zz_outer_environment.pth").write_text(
        "".join(f"import site; site.addsitedir({p!r})\n" for p in outer))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(VIRTUAL_ENV=str(venv), PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}", **{SANDBOX_ENV: "1"})
    # the copy installed in the new environment, as the README's `pip install -e .` leaves it (the `ifg-warp`
    # command, and `ifg_warp` / `ifg_warp.kernels` imported from the copy, never from this checkout: a block that
    # builds or installs the kernel bundle writes into the copy); no dependency is fetched, they are all above
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--no-index", "-e", str(src)], check=True, capture_output=True, timeout=300, env=env)
    return src, env


@pytest.mark.slow
# blocks that .ci/run runs verbatim are left to it; inside a documented command's sandbox (a block that runs the test
# suite) none is collected, so the suite does not recurse into itself
@pytest.mark.parametrize("block", [b for b in BLOCKS if b.lang in SHELL and b.not_run is None
                                   and not run_by_ci(b.code, CI_SCRIPT.read_text()) and not os.environ.get(SANDBOX_ENV)],
                         ids=lambda b: b.id)
def test_shell_block_runs(block, tmp_path):
    cwd, env = _sandbox(tmp_path)
    r = _run(["bash", "-e", "-o", "pipefail", "-c", block.code], block, cwd=cwd, env=env)
    assert r.returncode == 0, f"{block.id} failed (exit {r.returncode}):\n{block.code}\n{r.stdout[-4000:]}\n{r.stderr[-6000:]}"
