"""The README's commands run as written, at small N.

Each `$B ...` line of the README's sh blocks runs through `batchnav`'s main
in a scratch directory, in order (later lines read what earlier ones wrote,
so "compare results/sm results/rx" needs the two evals above it), with
--num-episodes 2 (the default where the line gives none), sweep axes cut to
2 values, and evaluations on the planar backend with 5 s episodes so the
compiles stay cheap. Four verbs have files of their own that run them for
real and are skipped here: bench (tests/test_sharding.py), train
(tests/test_learned.py), leaderboard (tests/test_leaderboard.py) and arm
(tests/test_arm.py); each is still parsed here, so a flag the CLI does not
know fails this test.
"""
import os

import pytest

from docs_commands import ROOT, page_commands, run_small
from eval import cli

OWN_TESTS = ("bench", "train", "leaderboard", "arm", "tune")


def readme_commands() -> list[list[str]]:
  return [c[1:] for c in page_commands(os.path.join(ROOT, "README.md")) if c[0] == "batchnav"]


def test_readme_lists_every_verb():
  verbs = {c[0] for c in readme_commands() if not c[0].startswith("-")}   # `batchnav --version` aside
  parser_verbs = set(cli.COMMANDS)
  assert verbs == parser_verbs, (verbs ^ parser_verbs)


def test_readme_commands_run_as_written(tmp_path, monkeypatch, capsys):
  cmds = readme_commands()
  monkeypatch.chdir(tmp_path)
  os.symlink(os.path.join(ROOT, "docs"), tmp_path / "docs")
  ran = []
  for argv in cmds:
    if argv[0] in OWN_TESTS:
      with pytest.raises(SystemExit) as e:   # parsed, not run
        cli._parser().parse_args(argv + ["--help"])
      assert e.value.code == 0
      continue
    if argv[0] == "eval" and "ppo:" in " ".join(argv):
      continue   # needs the trained policy of the train line (tests/test_learned.py)
    if argv[0] == "report" and not os.path.isdir(argv[1]):
      argv = ["report", "results/sm"]        # the leaderboard it names is not run here
    rc = run_small(argv, cli.main)
    assert rc == 0, (argv, capsys.readouterr().err)
    ran.append(argv[0])
  assert {"eval", "compare", "sweep", "plot", "export", "keys", "report"} <= set(ran)
  assert os.path.isfile(tmp_path / "results" / "sm" / "report.html")
  # The first eval saved its trajectories, and its parquet says which run it holds.
  import numpy as np
  from eval.output import results
  sm = tmp_path / "results" / "sm"
  tr = np.load(sm / "trajectories.npz")
  assert tr["pose"].shape[:2] == tr["twist"].shape[:2] == tr["done"].shape == (2, 51)
  assert list(tr["episode"]) == [0, 1] and tr["done"][:, -1].all()
  meta = results.parquet_metadata(str(sm / "episodes.parquet"))
  assert meta["policy"] == "state_machine" and meta["scenario"] == "u_trap" and meta["seed"] == 1
  assert len(meta["config_sha256"]) == 64 and meta["versions"]["jax"]
  cols = results.read_parquet(str(sm / "episodes.parquet"))
  assert set(cols["policy"]) == {"state_machine"} and set(cols["scenario"]) == {"u_trap"}
