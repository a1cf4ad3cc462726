"""The docs' result tables, one module each, reproducible with one command:

  python -m eval.experiments NAME --num-episodes N [--seed S] [--out docs/results]

NAME is one of memory_effect, rosbot_controllers, control_period
(outcome_tables.py), backend_agreement, contacts, drives, physics_settings. Each writes
NAME.json (every number, with versions and device) and NAME.md (the table).
"""
from __future__ import annotations

import argparse
import os
import sys

import jax

from eval import experiments
from eval.experiments import backend_agreement, contacts, drives, outcome_tables, physics_settings

RUNNERS = {"backend_agreement": backend_agreement.backend_agreement, "contacts": contacts.contacts,
           "drives": drives.drives, "physics_settings": physics_settings.physics_settings}


def parser() -> argparse.ArgumentParser:
  ap = experiments.argument_parser("python -m eval.experiments", __doc__)
  ap.add_argument("name", choices=sorted(outcome_tables.TABLES) + sorted(RUNNERS), help="the table to reproduce")
  ap.add_argument("--num-episodes", type=int, default=1000, help="episodes per row (default 1000)")
  ap.add_argument("--seed", type=int, default=0, help="random seed of the worlds (default 0)")
  ap.add_argument("--batch-size", type=int, default=None, help="worlds per compiled batch (default: as batchnav eval)")
  ap.add_argument("--out", default="docs/results", help="directory for NAME.json and NAME.md (default docs/results)")
  ap.add_argument("--only", action="append", default=[], help="only rows of this scenario (repeatable)")
  return ap


def main(argv=None):
  a = parser().parse_args(argv)
  os.makedirs(a.out, exist_ok=True)
  print(f"{a.name} on {jax.devices()[0]}", file=sys.stderr)
  if a.name in RUNNERS:
    print(RUNNERS[a.name](a.num_episodes, a.seed, a.out, a.batch_size))
  else:
    print(outcome_tables.run_table(a.name, a.num_episodes, a.seed, a.out, a.batch_size, tuple(a.only)))


if __name__ == "__main__":
  main()
