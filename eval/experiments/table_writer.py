"""The one table writer of the experiments: markdown tables with the command
that made them in a leading comment, written atomically beside the JSON
report that holds every number behind them."""
from __future__ import annotations

import os

from eval.output import results


def row(*cells) -> str:
  """One markdown table row."""
  return "| " + " | ".join(str(c) for c in cells) + " |"


def header(*columns) -> list[str]:
  """A table's header row and its separator."""
  return [row(*columns), "|" + "---|" * len(columns)]


def command(name: str, n: int, seed: int, extra: str = "", versions: dict | None = None) -> str:
  """The comment line naming the command (and the device) behind a table."""
  where = f" ({versions['device']}, jax {versions['jax']})" if versions else ""
  return f"<!-- python -m eval.experiments {name}{extra} --num-episodes {n} --seed {seed}{where} -->"


def write(out: str, name: str, report: dict | None, lines: list[str]) -> str:
  """NAME.json (the report, if given) and NAME.md (the lines) in out (made if
  missing); returns the text."""
  os.makedirs(out, exist_ok=True)
  if report is not None:
    results.write_json(os.path.join(out, f"{name}.json"), report)
  text = "\n".join(lines) + "\n"
  results.write_text(os.path.join(out, f"{name}.md"), text)
  return text
