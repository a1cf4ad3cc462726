"""The commands a page of documentation shows, and how the tests shrink them.

A runnable command is a line of a ```sh fence that starts with `batchnav`,
`$B` (the README's alias), `.venv/bin/batchnav`, `python -m MODULE` or
`.venv/bin/python ...`; a trailing `\\` continues it on the next line and
`  # ...` ends it. Synopses with placeholders belong in ```text fences, which
are not commands. `hidden_commands` finds command-looking lines anywhere
else (other fences, indented blocks) so a page cannot show a command no test
runs.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
import re
import shlex
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHEAP = ["--set", "env.backend=planar", "--set", "env.time_limit=5"]
MJX_ONLY = ("env.contact_slots=",)   # refused on the planar backend
_PREFIXES = ("batchnav ", "$B ", ".venv/bin/batchnav ", "python -m ", "python3 -m ", ".venv/bin/python ")
_LOOKS_LIKE = re.compile(r"^\s*(\$B |batchnav |\.venv/bin/batchnav |\.venv/bin/python |python3? -m (eval|mjx_env|policies))")


def _join(block: str) -> list[str]:
  out = []
  for line in block.replace("\\\n", " ").splitlines():
    line = line.split("  #")[0].strip()
    if line:
      out.append(line)
  return out


def page_commands(path: str) -> list[list[str]]:
  """Every command of the page's ```sh fences, in page order, as argv
  lists: ["batchnav", verb, ...] for the CLI, ["python", "-m", module, ...]
  or ["python", script, ...] otherwise."""
  text = open(path).read()
  cmds = []
  for block in re.findall(r"```sh\n(.*?)```", text, re.S):
    for line in _join(block):
      if not line.startswith(_PREFIXES):
        continue
      argv = shlex.split(line)
      head = argv[0]
      if head in ("batchnav", "$B", ".venv/bin/batchnav"):
        cmds.append(["batchnav", *argv[1:]])
      else:
        cmds.append(["python", *argv[1:]])
  return cmds


def hidden_commands(path: str) -> list[str]:
  """Command lines outside ```sh fences: in other fences or in indented
  (4-space) code blocks."""
  text = open(path).read()
  found = []
  for lang, block in re.findall(r"```(\w*)\n(.*?)```", text, re.S):
    if lang not in ("sh", "text"):
      found += [ln for ln in _join(block) if _LOOKS_LIKE.match(ln)]
  rest = re.sub(r"```.*?```", "", text, flags=re.S)
  for line in rest.splitlines():
    if line.startswith("    ") and _LOOKS_LIKE.match(line):
      found.append(line.strip())
  return found


def small(argv: list[str]) -> list[str]:
  """A CLI argv (without the leading "batchnav") cut to a test's size:
  2 episodes, the planar backend with 5 s episodes (without the MJX-only
  `env.contact_slots`), sweep axes of 2 values, no plots or progress."""
  argv = list(argv)
  if argv[0] in ("eval", "sweep"):
    if "--num-episodes" in argv:
      argv[argv.index("--num-episodes") + 1] = "2"
    else:
      argv += ["--num-episodes", "2"]
    if "--batch-size" in argv:
      i = argv.index("--batch-size")
      del argv[i:i + 2]
    # MJX-only settings go with the MJX backend the test replaces
    for i in reversed(range(len(argv) - 1)):
      if argv[i] == "--set" and argv[i + 1].startswith(MJX_ONLY):
        del argv[i:i + 2]
    argv += [*CHEAP, "--no-plots", "--quiet"]
  if argv[0] == "sweep":
    for i, a in enumerate(argv):
      if a == "--grid":
        key, _, spec = argv[i + 1].partition("=")
        if ":" in spec:
          lo, hi, _ = spec.split(":")
          argv[i + 1] = f"{key}={lo}:{hi}:2"
        else:
          argv[i + 1] = f"{key}={','.join(spec.split(',')[:2])}"
  if argv[0] in ("export", "compare", "plot"):
    argv += ["--quiet"]
  return argv


_DONE: dict[str, str] = {}   # a shrunk eval or sweep (its --out aside) -> where its run wrote


def run_small(argv: list[str], main) -> int:
  """`main(small(argv))`: a page's CLI command run at a test's size. An eval
  or sweep that shrinks to a command this test process already ran (the
  same parsed arguments, its --out aside; pages show the same evaluation at
  64 and at 1,000 episodes) gets a copy of that run's output directory
  instead: the same command writes the same records."""
  import shutil
  from eval import cli
  args = small(argv)
  if args[0] not in ("eval", "sweep") or "--out" not in args:
    return main(args)
  ns = vars(cli._parser().parse_args(args))
  out = os.path.abspath(ns.pop("out"))
  key = repr(sorted(ns.items()))
  if key in _DONE and os.path.isdir(_DONE[key]) and not os.path.exists(out):
    shutil.copytree(_DONE[key], out)
    return 0
  rc = main(args)
  if rc == 0:
    _DONE[key] = out
  return rc


def python_parser(argv: list[str]):
  """The argument parser of a `python ...` command and the arguments it gets."""
  if argv[1] == "-m":
    module, args = argv[2], argv[3:]
    if module == "eval.experiments":
      from eval.experiments.__main__ import parser
      return parser(), args
    mod = importlib.import_module(module)
    return mod.parser(), args
  path, args = os.path.join(ROOT, argv[1]), argv[2:]
  name = "doc_script_" + os.path.splitext(os.path.basename(path))[0]
  spec = importlib.util.spec_from_file_location(name, path)
  mod = importlib.util.module_from_spec(spec)
  sys.modules[name] = mod   # dataclasses look their module up there
  spec.loader.exec_module(mod)
  return mod.parser(), args
