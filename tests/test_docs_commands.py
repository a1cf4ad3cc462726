"""Every command on every page of docs/ runs as written, at small N.

Each page's ```sh commands (tests/docs_commands.py) run in a scratch copy of
the project's docs, in page order, through `batchnav`'s main, cut to 2
episodes on the planar backend with 5 s episodes and no plots. Commands whose
verbs have tests of their own (bench, train, leaderboard, arm, tune), an eval
of a PPO policy the page trains first, and `python ...` lines (the doc
tables' experiment scripts, the host-controller timing script) are parsed
with their real argument parsers, not run, and so is a command that reads
the output directory of one of those: an unknown flag or a bad choice
still fails here. An eval or sweep that shrinks to one already run (a page
showing the same evaluation at 64 and at 1,000 episodes) gets a copy of that
run's directory (docs_commands.run_small). No page may hide a command outside a ```sh fence.
"""
import glob
import os
import shutil

import pytest

from docs_commands import ROOT, hidden_commands, page_commands, python_parser, run_small
from eval import cli

PAGES = sorted(os.path.basename(p) for p in glob.glob(os.path.join(ROOT, "docs", "*.md")))
PARSE_ONLY = ("bench", "train", "leaderboard", "arm", "tune")


def test_no_page_hides_a_command():
  for page in ["README.md"] + [os.path.join("docs", p) for p in PAGES]:
    assert hidden_commands(os.path.join(ROOT, page)) == [], page


def test_pages_show_commands():
  """The pages a user follows step by step have commands this file runs."""
  with_commands = {p for p in PAGES if page_commands(os.path.join(ROOT, "docs", p))}
  assert {"your_controller.md", "maps.md", "barn.md", "baselines.md", "leaderboard.md",
          "learned.md", "arm.md"} <= with_commands


@pytest.mark.parametrize("page", [p for p in PAGES if page_commands(os.path.join(ROOT, "docs", p))])
def test_page_commands_run_as_written(page, tmp_path, monkeypatch, capsys):
  cmds = page_commands(os.path.join(ROOT, "docs", page))
  shutil.copytree(os.path.join(ROOT, "docs"), tmp_path / "docs")
  os.symlink(os.path.join(ROOT, "assets"), tmp_path / "assets")
  monkeypatch.chdir(tmp_path)
  not_run = set()     # --out of the commands only parsed: what reads them is only parsed too
  for argv in cmds:
    if argv[0] == "python":
      ap, args = python_parser(argv)
      ap.parse_args(args)
      continue
    argv = argv[1:]
    if (argv[0] in PARSE_ONLY or (argv[0] == "eval" and "ppo:" in " ".join(argv))
        or not_run & set(argv[1:])):
      cli._parser().parse_args(argv)
      if "--out" in argv:
        not_run.add(argv[argv.index("--out") + 1])
      continue
    rc = run_small(argv, cli.main)
    assert rc == 0, (page, argv, capsys.readouterr().err)
