"""batchnav evaluation: rollouts, metrics, statistics, sweeps, results, CLI."""
from eval.evaluation import EvalResult, evaluate

__all__ = ["evaluate", "EvalResult"]
