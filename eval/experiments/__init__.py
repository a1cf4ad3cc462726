"""Experiments: the docs' result tables and the throughput benchmark."""


def argument_parser(prog: str, doc: str):
  """An experiment's command line, its `--help` opening with the module's
  docstring as written (each experiment says there what it measures)."""
  import argparse
  return argparse.ArgumentParser(prog=prog, description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
