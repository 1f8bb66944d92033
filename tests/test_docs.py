"""The documentation: every example in README.md and docs/ runs (or, marked as needing several
machines or a long run, parses against the real argument parser), the site builds with
``mkdocs build --strict`` and opens in headless Chromium, and the reference follows the code.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import chromium

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
BLOCK = re.compile(r"(?:<!-- example: not run \((?P<why>[^)]*)\) -->\n)?"
                   r"```(?P<lang>sh|python)\n(?P<code>.*?)```", re.S)


def examples(page: Path) -> list[dict]:
    """The page's shell and Python blocks, in order, each with why it is not run (None: it
    is run)."""
    text = page.read_text()
    return [{"lang": m["lang"], "code": m["code"], "why": m["why"],
             "line": text[:m.start()].count("\n") + 1} for m in BLOCK.finditer(text)]


def commands(code: str) -> list[list[str]]:
    """The commands a shell block runs (heredoc bodies, comments, redirections, ``sudo`` and
    variable assignments left out), each as its argv."""
    code = re.sub(r"<<'?(\w+)'?\n.*?\n\1\n", "\n", code.replace("\\\n", " "), flags=re.S)
    out = []
    for line in code.splitlines():
        words, current = shlex.split(line, comments=True), []
        for w in words + ["&&"]:
            if w in ("&&", "||", "|", ";"):
                while current and (current[0] == "sudo" or re.match(r"\w+=", current[0])):
                    current.pop(0)
                if current:
                    out.append(current)
                current = []
            else:
                current.append(w)
    cleaned = []
    for argv in out:  # redirections: "> file", "2>&1"
        args, skip = [], False
        for w in argv:
            if skip:
                skip = False
            elif w in (">", ">>", "<", "2>"):
                skip = True
            elif not re.match(r"\d?>&?\d*$", w):
                args.append(w)
        cleaned.append(args)
    return cleaned


def parse_checked(argv: list[str]) -> str | None:
    """Why a command of a block that is not run would not run (None: its program exists and,
    for ``swarm``, the real parser takes its options)."""
    from swarm.cli import build_parser

    if argv[0] == "swarm":
        try:
            build_parser().parse_args(argv[1:])
        except SystemExit as exc:
            return f"swarm refuses {shlex.join(argv)} (exit {exc.code})"
        return None
    return None if shutil.which(argv[0]) else f"{argv[0]}: no such program"


def test_examples_are_found_and_each_block_is_run_or_says_why_not():
    found = {p.name: examples(p) for p in PAGES}
    assert sum(len(v) for v in found.values()) >= 20
    assert any(e["why"] is None for e in found["README.md"])  # the tour runs
    for page in ("testing.md", "analysis.md"):  # each guide starts with an example that runs
        assert found[page][0]["why"] is None, page
    for blocks in found.values():
        assert all(e["why"] is None or e["why"].strip() for e in blocks)
    assert commands("sudo FOO=1 swarm run --steps 3 > x.json && swarm check a.mcap | head\n") \
        == [["swarm", "run", "--steps", "3"], ["swarm", "check", "a.mcap"], ["head"]]


@pytest.mark.parametrize("page", [p for p in PAGES if examples(p)],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_every_example_runs_or_parses(page, tmp_path):
    """A page's blocks run in order in one scratch folder (a later block may use what an
    earlier one wrote), with the repository's docs/ at hand; the blocks marked not run parse."""
    (tmp_path / "docs").symlink_to(ROOT / "docs")
    env = dict(os.environ, PATH=os.pathsep.join([str(Path(sys.executable).parent),
                                                  os.environ.get("PATH", "")]))
    for e in examples(page):
        where = f"{page.relative_to(ROOT)}:{e['line']}"
        if e["why"] is not None:
            if e["lang"] == "python":
                compile(e["code"], where, "exec")
                continue
            problems = [p for argv in commands(e["code"]) if (p := parse_checked(argv))]
            assert not problems, f"{where}: {problems}"
            continue
        argv = (["bash", "-e", "-c", e["code"]] if e["lang"] == "sh"
                else [sys.executable, "-c", e["code"]])
        p = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True,
                           timeout=240)
        assert p.returncode == 0, f"{where} exited {p.returncode}:\n{p.stdout[-1500:]}" \
                                  f"\n{p.stderr[-1500:]}"


def test_the_site_builds_strictly_and_opens_in_chromium(tmp_path):
    site = tmp_path / "site"
    p = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(site)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))
    assert p.returncode == 0, p.stderr[-3000:]
    import matplotlib.image

    for page, words in (("index.html", "Where to start"),
                        ("reference/commands.html", "swarm check")):
        html = (site / page).read_text()
        assert words in html and "fonts.googleapis" not in html, page  # offline: no fonts
        shot = tmp_path / f"{page.replace('/', '_')}.png"
        r = chromium((site / page).as_uri(), f"--screenshot={shot}", "--window-size=1200,900",
                     "--enable-logging=stderr", "--v=0")
        assert r.returncode == 0 and shot.exists(), r.stderr[-2000:]
        console = [line for line in r.stderr.splitlines() if ":CONSOLE" in line]
        assert not console, f"{page}: {console}"
        img = matplotlib.image.imread(shot)
        colors = {tuple(c) for c in (img[::7, ::7, :3] * 255).astype(int).reshape(-1, 3)}
        assert len(colors) > 20, f"{page}: the screenshot is (nearly) blank"


def test_the_reference_follows_the_parser_and_the_structs():
    import msgspec

    from swarm.cli import build_parser
    from swarm.commands.reference import commands_page, sub_commands
    from swarm.commands.reference_files import files_page
    from swarm.kernel.scenario import Channel, Scenario

    parser = build_parser()
    full = commands_page(parser)
    run = sub_commands(parser)["run"]
    pace = next(a for a in run._actions if "--pace" in a.option_strings)
    run._remove_action(pace)
    for s in pace.option_strings:
        run._option_string_actions.pop(s)
    for group in run._action_groups:
        if pace in group._group_actions:
            group._group_actions.remove(pace)
    fewer = commands_page(parser)
    section = lambda page: page.split("## swarm run\n", 1)[1].split("\n## ", 1)[0]  # noqa: E731
    assert "`--pace`" in section(full) and "`--pace`" not in section(fewer)
    assert "## swarm sim" in fewer  # the rest is still there

    def without(struct, name, **types):
        fields = [(f.name, types.get(f.name, f.type),
                   msgspec.field(default_factory=f.default_factory)
                   if f.default_factory is not msgspec.NODEFAULT else f.default)
                  for f in msgspec.structs.fields(struct) if f.name != name]
        return msgspec.defstruct(struct.__name__, fields, frozen=True)

    page = files_page()
    assert "`sigma_db`" in page and "### [truth]" in page and "[0.01, 50]" in page
    assert "### [truth]" not in files_page(without(Scenario, "truth"))
    channel = without(Channel, "sigma_db")
    smaller = files_page(without(Scenario, "", channel=channel))
    assert "`sigma_db`" not in smaller.split("### [channel]", 1)[1].split("###", 1)[0]
