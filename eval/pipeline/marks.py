"""Where a process's time went: the process's age, in seconds since it
began, at the steps of its start and its evaluation (MARKS), which
summary.json's `timing.marks` holds and `BATCHNAV_MARKS=1` prints at the
exit (eval/launch.py). Imports nothing beyond the standard library.
"""
from __future__ import annotations

import json
import os

MARKS: dict[str, float] = {}
MARKS_PREFIX = "batchnav marks: "


def process_age_s() -> float | None:
  """Seconds since this process started (Linux's /proc, at the kernel's
  clock tick; None elsewhere)."""
  try:
    with open("/proc/self/stat") as f:
      start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
    with open("/proc/uptime") as f:
      uptime = float(f.read().split()[0])
    return round(uptime - start_ticks / os.sysconf("SC_CLK_TCK"), 3)
  except (OSError, ValueError, IndexError):
    return None


def mark(name: str) -> None:
  """Records in MARKS that the process reached `name` now (the first time only)."""
  if name not in MARKS:
    age = process_age_s()
    if age is not None:
      MARKS[name] = age


def ordered() -> dict[str, float]:
  """MARKS in the order the process reached them."""
  return dict(sorted(MARKS.items(), key=lambda kv: kv[1]))


def line() -> str:
  """Every mark as one line: MARKS_PREFIX, then JSON."""
  return MARKS_PREFIX + json.dumps(ordered())
