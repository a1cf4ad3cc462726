"""eval.experiments.gpu_rows: every command of every part parses with its
real argument parser (a renamed flag fails here, not on a leased GPU), bad
parts and budgets are one line and exit 2, and a budget too short for any
command skips them all and still writes the manifest with the versions,
which a child process reads: the driver itself never opens the device
(JAX would hold most of a GPU's memory from the commands it starts)."""
import json
import os
import subprocess
import sys

import pytest

from docs_commands import python_parser
from eval import cli
from eval.experiments import gpu_rows


@pytest.mark.parametrize("part", gpu_rows.PART_NAMES)
def test_every_command_parses(part, tmp_path):
  cmds = gpu_rows._parts(str(tmp_path))[part]
  assert cmds, part
  for name, limit, args in cmds:
    assert 0 < limit <= 600, name
    while args[:1] == ["-X"]:   # an interpreter option (-X importtime) before the module
      args = args[2:]
    if args[:2] == gpu_rows.BN:
      cli._parser().parse_args(args[2:])
    else:
      ap, rest = python_parser(["python", *args])
      ap.parse_args(rest)
    outs = [args[i + 1] for i, a in enumerate(args) if a == "--out"]
    assert all(o.startswith(str(tmp_path)) for o in outs), (name, outs)   # everything lands under OUT


@pytest.mark.parametrize("argv,field", [(["--parts", "x2s,nope"], "--parts"), (["--parts", ","], "--parts"),
                                        (["--budget", "0"], "--budget")])
def test_bad_input_is_one_line(argv, field, tmp_path, capsys):
  assert gpu_rows.main(argv + ["--out", str(tmp_path)]) == 2
  err = capsys.readouterr().err.strip()
  assert "\n" not in err and field in err, err
  assert not (tmp_path / "rows.json").exists()


def test_short_budget_skips_and_writes_the_manifest(tmp_path):
  rc = gpu_rows.main(["--parts", "h,mi", "--budget", str(gpu_rows.MIN_START - 1), "--out", str(tmp_path)])
  assert rc == 1                       # nothing ran: not a success
  m = json.loads((tmp_path / "rows.json").read_text())
  assert m["commands"] == []
  assert [s["name"] for s in m["skipped"]] == ["host_policy_only", "host_loop", "map_index"]
  assert m["versions"]["jax"] and m["parts"] == ["h", "mi"]


def test_the_driver_never_imports_jax(tmp_path):
  code = ("import sys; from eval.experiments import gpu_rows; "
          f"rc = gpu_rows.main(['--parts', 'h', '--budget', '1', '--out', {str(tmp_path)!r}]); "
          "assert 'jax' not in sys.modules, 'jax imported'; print(rc)")
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  r = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=300)
  assert r.returncode == 0 and r.stdout.split()[-1] == "1", r.stderr[-2000:]
  assert json.loads((tmp_path / "rows.json").read_text())["versions"]["jax"]
