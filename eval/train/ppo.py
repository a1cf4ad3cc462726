"""A learned baseline: brax's PPO (brax.training.agents.ppo) on NavEnv.

`train(scenario, robot, num_timesteps, out_dir, ...)` runs
`brax.training.agents.ppo.train.train` on `NavEnv(scenario, normalize_action=True)`
and writes a saved policy (policy.json + params.npz, read by
`policies.learned.load_ppo`, usable as `--policy ppo:OUT_DIR`) and its learning
curve (progress.csv, progress.json, learning_curve.png) into `out_dir`. The
policy is saved after every evaluation too (policy.json's training.finished
false until the final save), so a run stopped early keeps a loadable policy.
With keep_checkpoints (`--keep-checkpoints`) each of those policies is also
kept, in checkpoints/step_N (N zero-padded to 10 digits, the step of its row
in progress.csv; the last is the final policy), so a checkpoint can be chosen
on worlds of its own (`batchnav eval --policy ppo:OUT/checkpoints/step_N`)
instead of taking the last.

The task, exactly as the trainer sees it:

- Observation, (obs_bins + 5 + num_ranges,) float32, NavEnv's flat observation
  (mjx_env.observation.flat; NavEnv._flat_obs before):
    [0, obs_bins)     lidar: ranges clipped to lidar_max (--obs-lidar-max; default
                      range_max), / lidar_max (or, --obs-lidar-scale log,
                      log(r / range_min) / log(lidar_max / range_min)), reshaped to
                      (obs_bins, num_rays / obs_bins) and min-pooled (bin 0 starts at
                      ray 0 = straight ahead, counterclockwise); 1 = nothing in range
    obs_bins          tanh(d / 3 m), d = goal distance in the odometry frame
    obs_bins + 1, +2  cos(b), sin(b), b = goal bearing in the odometry frame [rad]
    obs_bins + 3, +4  v / v_max, w / w_max (the applied, limited twist)
    obs_bins + 5 ...  range sensors min(r, 1 m), in RobotSpec.ranges.names order (ROSbot)
  With normalize_observations (default) brax normalizes it by a running
  mean / std (Welford), saved with the policy.
- Action, (2,) in [-1, 1]: clip(a, -1, 1) * (v_max, w_max) is the commanded
  twist (m/s, rad/s), then the robot's acceleration limits apply. The policy is
  brax's tanh-normal; the saved policy acts with its mode, tanh(mean).
- Reward, NavEnv.step's and nothing else, per control step, with the
  reward_* weights (mjx_env.env.RewardWeights; defaults in brackets):
    +reward_progress [1] per metre of progress (goal distance before - after),
    -reward_contact [1] per contact onset (a new collision),
    +reward_success [5] once, on the step the episode succeeds,
    -reward_turn_change [0] * |w after - w before| / w_max (the applied yaw
     rate's change over the step: a smoothness term),
    -reward_near [0] * clip(1 - clearance / reward_near_margin [0.1 m], 0, 1)
     (the footprint's clearance after the step: full at contact, 0 beyond the
     margin); 0 after the episode ended.
  The `reward_scaling` option multiplies it inside the PPO loss only.
- Episodes: brax's training wrappers (train's wrap_env: VmapWrapper,
  EpisodeWrapper(episode_length), AutoResetWrapper). episode_length defaults to
  env.config.num_control_steps (the time limit), so brax truncates exactly where
  NavEnv times out; NavEnv ends an episode earlier at success, stuck, a
  non-finite state, or the first contact with env.terminate_on_collision.
  AutoResetWrapper restarts a finished episode from that environment's first
  state (same world); with num_resets_per_eval >= 1 (default 1) every training
  environment draws a new world from a new key before each evaluation.
- Domain randomization is the scenario's own: each reset key draws a world
  (obstacle counts, sizes, places, start and goal) from the scenario config's
  distributions, plus the env.* sensor and odometry noise; no other terms.
- Evaluation (progress): brax's evaluator, deterministic (the mean action),
  num_eval_envs episodes of episode_length steps on keys of its own (never the
  training keys); OutcomeMetrics below adds per-episode success and collision
  indicators read from the episode's outcome, so each progress row has the mean
  return, the success rate (with its Wilson 95% interval) and the collision rate.

Bad input raises ConfigError (one line) before anything compiles.
"""
from __future__ import annotations

import csv
import dataclasses
import functools
import io
import os
import sys
import time
from typing import Any, Iterable

import numpy as np

from mjx_env import observation as obs_lib
from mjx_env import robots, scenarios, struct
from mjx_env.env import COLLISION, SUCCESS, EnvConfig, NavEnv, RewardWeights
from mjx_env.struct import ConfigError
from policies import learned

S = struct.static
ALGOS = ("ppo",)
BACKENDS = ("planar", "mjx")


def _reward_field(name: str):
  """TrainConfig's field for RewardWeights' field `name` (same default, bounds, doc)."""
  f = {f.name: f for f in dataclasses.fields(RewardWeights)}[name]
  return S(f.default, lo=f.metadata["lo"], hi=f.metadata["hi"], doc=f.metadata["doc"])


@struct.dataclass
class TrainConfig:
  """brax PPO settings (arguments of brax.training.agents.ppo.train.train)."""
  num_timesteps: int = S(1_000_000, lo=1, doc="environment steps to train for (brax rounds up)")
  seed: int = S(0, lo=0, doc="brax's seed: network init, training and evaluation keys")
  num_envs: int = S(256, lo=1, hi=1 << 20, doc="parallel training environments")
  episode_length: int = S(0, lo=0, hi=1 << 20, doc="control steps per episode; 0: env.config.num_control_steps")
  learning_rate: float = S(3e-4, lo=1e-8, hi=1.0, doc="Adam learning rate")
  entropy_cost: float = S(1e-3, lo=0.0, hi=10.0, doc="entropy bonus weight in the PPO loss")
  discounting: float = S(0.97, lo=0.0, hi=1.0, doc="discount per control step")
  gae_lambda: float = S(0.95, lo=0.0, hi=1.0, doc="GAE lambda")
  clipping_epsilon: float = S(0.2, lo=0.0, hi=1.0, doc="PPO ratio clip")
  unroll_length: int = S(10, lo=1, hi=10000, doc="steps per unroll")
  batch_size: int = S(256, lo=1, hi=1 << 20, doc="unrolls per minibatch")
  num_minibatches: int = S(8, lo=1, hi=4096, doc="minibatches per update")
  num_updates_per_batch: int = S(4, lo=1, hi=1000, doc="passes over the batch")
  num_evals: int = S(10, lo=2, hi=10000, doc="evaluations (progress rows), the first before training")
  num_eval_envs: int = S(64, lo=1, hi=1 << 20, doc="episodes per evaluation")
  num_resets_per_eval: int = S(1, lo=0, hi=1000, doc="host resets (new worlds) per evaluation interval")
  reward_scaling: float = S(1.0, lo=1e-6, hi=1e6, doc="reward multiplier in the loss")
  max_grad_norm: float = S(1.0, lo=0.0, hi=1e6, doc="gradient clip norm; 0: none")
  normalize_observations: bool = S(True, doc="running mean / std observation normalizer")
  policy_hidden: str = S("64,64", doc="policy MLP hidden layer sizes, comma list")
  value_hidden: str = S("64,64", doc="value MLP hidden layer sizes, comma list")
  activation: str = S("swish", choices=learned.ACTIVATIONS, doc="hidden activation (flax.linen)")
  obs_bins: int = S(36, lo=1, hi=100000, doc="lidar bins of the observation (must divide num_rays)")
  obs_lidar_max: float = S(0.0, lo=0.0, hi=1000.0, doc="range [m] the observation's lidar bins are clipped "
                                                   "to and divided by; 0: the lidar's range_max")
  obs_lidar_scale: str = S("linear", choices=obs_lib.LIDAR_SCALES,
                           doc="the observation's lidar scale: linear r / lidar_max, or "
                               "log(r / range_min) / log(lidar_max / range_min)")
  keep_checkpoints: bool = S(False, doc="also keep the policy of every evaluation, each a loadable "
                                        "policy directory checkpoints/step_N (N = progress.csv's step)")
  # NavEnv's RewardWeights as train.reward_* fields: defaults, bounds and docs from there
  reward_progress: float = _reward_field("progress")
  reward_contact: float = _reward_field("contact")
  reward_success: float = _reward_field("success")
  reward_turn_change: float = _reward_field("turn_change")
  reward_near: float = _reward_field("near")
  reward_near_margin: float = _reward_field("near_margin")

  def check(self, prefix="train."):
    struct.validate(self, prefix)
    parse_hidden(self.policy_hidden, prefix + "policy_hidden")
    parse_hidden(self.value_hidden, prefix + "value_hidden")
    struct.require((self.batch_size * self.num_minibatches) % self.num_envs == 0,
                   f"{prefix}batch_size * num_minibatches = {self.batch_size * self.num_minibatches} "
                   f"must be a multiple of {prefix}num_envs={self.num_envs}")

  @property
  def reward_weights(self) -> RewardWeights:
    return RewardWeights(**{n: getattr(self, "reward_" + n) for n in struct.field_names(RewardWeights)})

  @property
  def policy_layers(self) -> tuple[int, ...]:
    return parse_hidden(self.policy_hidden)

  @property
  def value_layers(self) -> tuple[int, ...]:
    return parse_hidden(self.value_hidden)


def parse_hidden(text, name: str = "--hidden") -> tuple[int, ...]:
  """"64,64" (or a sequence of ints) -> (64, 64); anything but positive integers
  is a ConfigError."""
  items = text.split(",") if isinstance(text, str) else list(text)
  try:
    sizes = tuple(int(s) if isinstance(s, (int, np.integer)) and not isinstance(s, bool)
                  else _int_text(s) for s in items)
  except ValueError:
    raise ConfigError(f"{name}={text!r}: expected a comma list of positive integers") from None
  if not sizes or any(s < 1 for s in sizes):
    raise ConfigError(f"{name}={text!r}: expected a comma list of positive integers")
  return sizes


def _int_text(s) -> int:
  s = str(s).strip()
  if not s.lstrip("-").isdigit():
    raise ValueError(s)
  return int(s)


def make_config(**kw) -> TrainConfig:
  """TrainConfig from keyword arguments (sequences allowed for the hidden
  sizes); an unknown name or bad value is a ConfigError."""
  names = struct.field_names(TrainConfig)
  bad = [k for k in kw if k not in names]
  if bad:
    raise ConfigError(f"train: unknown option {bad[0]!r}; options: {', '.join(names)}")
  if "num_envs" in kw and "batch_size" not in kw:
    kw["batch_size"] = kw["num_envs"]   # keeps batch_size * num_minibatches a multiple of num_envs
  for k in ("policy_hidden", "value_hidden"):
    if k in kw and not isinstance(kw[k], str):
      kw[k] = ",".join(str(s) for s in parse_hidden(kw[k], k))
  cfg = TrainConfig(**kw)
  cfg.check()
  return cfg


def _spec_lib():
  """The run-spec module (config resolution of --set keys)."""
  try:
    from eval.pipeline import spec
  except ImportError:  # pragma: no cover - before the eval/ restructure
    from eval import config as spec
  return spec


def _results():
  try:
    from eval.output import results
  except ImportError:  # pragma: no cover - before the eval/ restructure
    from eval import results
  return results


def resolve_env(scenario: str, robot: str | None = None, sets: Iterable[str] | dict = (),
                backend: str = "planar"):
  """(scenario_config, env_config) from names, backend and --set overrides of
  scenario. / env. fields (there is no policy namespace in training)."""
  spec_lib = _spec_lib()
  cfg_cls, _ = scenarios.get(scenario)
  if backend not in BACKENDS:
    raise ConfigError(f"--backend={backend!r}: must be one of {', '.join(BACKENDS)}")
  pairs = list(sets.items()) if isinstance(sets, dict) else spec_lib.parse_sets(sets)
  pairs = [(k, v if isinstance(v, str) else str(v)) for k, v in pairs]
  for k, _ in pairs:
    if k.startswith("policy."):
      raise ConfigError(f"--set {k}: training has no policy. fields (use the train options)")
  for k, v in pairs:
    if k in ("robot", "env.robot"):
      robot = v
  robot = robot or EnvConfig().robot
  asset = next((v for k, v in pairs if k in ("robot_asset", "env.robot_asset")), "")
  robots.get(robot, asset)
  objs = {"scenario": cfg_cls(), "env": EnvConfig(robot=robot, backend=backend)}
  for k, v in pairs:
    if k not in ("robot", "env.robot"):
      objs = spec_lib.apply(objs, k, v)
  objs["scenario"].check("scenario.")
  objs["env"].check("env.")
  return objs["scenario"], objs["env"]


def outcome_metrics_env(env: NavEnv):
  """env wrapped by OutcomeMetrics (built lazily: brax is imported on use)."""
  from brax.envs.base import Wrapper

  class OutcomeMetrics(Wrapper):
    """Adds state.metrics "success" / "collision": 1.0 on the step an episode
    ends with that outcome, else 0.0 (brax's evaluator sums them per episode,
    so their means are the success and collision rates). Reward unchanged."""

    def reset(self, rng):
      import jax
      import jax.numpy as jnp
      s = self.env.reset(rng)
      z = jnp.zeros((), jnp.float32)
      s = s.replace(metrics={**s.metrics, "success": z, "collision": z})
      # Strongly typed leaves (NavEnv's reset outcome is a weak int32): a reset
      # state and a stepped one then have the same types, so brax's evaluator
      # compiles its unroll once, not once per input kind.
      return jax.tree.map(lambda x: x.astype(x.dtype) if hasattr(x, "astype") else x, s)

    def step(self, state, action):
      was_done = state.pipeline_state.episode.done
      s = self.env.step(state, action)
      ep = s.pipeline_state.episode
      ended = ep.done & ~was_done
      return s.replace(metrics={**s.metrics,
                                "success": (ended & (ep.outcome == SUCCESS)).astype("float32"),
                                "collision": (ended & (ep.outcome == COLLISION)).astype("float32")})

  return OutcomeMetrics(env)


# ---- progress ---------------------------------------------------------------
COLUMNS = ("step", "wall_s", "train_walltime_s", "steps_per_s", "eval_reward", "eval_reward_std",
           "success_rate", "success_ci95_lo", "success_ci95_hi", "collision_rate",
           "eval_episode_length", "eval_episodes", "policy_loss", "v_loss", "entropy_loss")


class Progress:
  """brax's progress_fn: one row per evaluation, printed and written
  (progress.csv, progress.json) each time."""

  def __init__(self, out_dir: str, num_eval_envs: int, header: dict, verbose: bool = True):
    self.out_dir, self.n, self.header, self.verbose = out_dir, num_eval_envs, header, verbose
    self.rows: list[dict] = []
    self.t0 = time.perf_counter()

  def __call__(self, step: int, metrics: dict) -> None:
    from eval.stats import statistics
    m = {k: float(np.asarray(v)) for k, v in metrics.items() if np.size(v) == 1}
    rate = m.get("eval/episode_success")
    k = int(round(rate * self.n)) if rate is not None else None
    ci = statistics.rate_summary(k, self.n)["ci95"] if k is not None else [None, None]
    row = {"step": int(step), "wall_s": time.perf_counter() - self.t0,
           "train_walltime_s": m.get("training/walltime"), "steps_per_s": m.get("training/sps"),
           "eval_reward": m.get("eval/episode_reward"), "eval_reward_std": m.get("eval/episode_reward_std"),
           "success_rate": rate, "success_ci95_lo": ci[0], "success_ci95_hi": ci[1],
           "collision_rate": m.get("eval/episode_collision"),
           "eval_episode_length": m.get("eval/avg_episode_length"), "eval_episodes": self.n,
           "policy_loss": m.get("training/policy_loss"), "v_loss": m.get("training/v_loss"),
           "entropy_loss": m.get("training/entropy_loss")}
    self.rows.append(row)
    if self.verbose:
      sps = f"{row['steps_per_s']:8.0f} steps/s" if row["steps_per_s"] is not None else " " * 14
      print(f"step {row['step']:>10d}  {row['wall_s']:7.1f} s  {sps}  return {row['eval_reward']:+.3f}  "
            f"success {rate:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]  collision {row['collision_rate']:.3f}",
            file=sys.stderr, flush=True)
    self.write()

  def write(self) -> None:
    results = _results()
    results.write_json(os.path.join(self.out_dir, "progress.json"), {**self.header, "rows": self.rows})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in self.rows:
      w.writerow({c: ("" if r[c] is None else r[c]) for c in COLUMNS})
    results.write_text(os.path.join(self.out_dir, "progress.csv"), buf.getvalue())


def plot_curve(rows: list[dict], path: str, title: str) -> None:
  """learning_curve.png: evaluation return and success rate (Wilson 95%) vs steps."""
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  x = np.asarray([r["step"] for r in rows], float)
  num = lambda key: np.asarray([np.nan if r[key] is None else r[key] for r in rows], float)  # noqa: E731
  fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.4))
  a1.plot(x, num("eval_reward"), "o-")
  sd = num("eval_reward_std")
  a1.fill_between(x, num("eval_reward") - sd, num("eval_reward") + sd, alpha=0.2)
  a1.set_xlabel("environment steps")
  a1.set_ylabel("evaluation return (mean +- sd)")
  a2.plot(x, num("success_rate"), "o-", label="success")
  a2.fill_between(x, num("success_ci95_lo"), num("success_ci95_hi"), alpha=0.2)
  a2.plot(x, num("collision_rate"), "s--", label="collision")
  a2.set_ylim(-0.02, 1.02)
  a2.set_xlabel("environment steps")
  a2.set_ylabel("rate (Wilson 95%)")
  a2.legend(loc="best")
  fig.suptitle(title, fontsize=9)
  fig.tight_layout()
  _results().write_png(path, fig)


# ---- saving -----------------------------------------------------------------
def checkpoint_dir(out_dir: str, step: int) -> str:
  """Where keep_checkpoints puts the policy of the evaluation at `step`."""
  return os.path.join(out_dir, "checkpoints", f"step_{int(step):010d}")


def save_policy(out_dir: str, params, spec: dict, normalize_observations: bool) -> None:
  """params.npz (normalizer mean / std, policy and value weights by path) and
  policy.json (written last: a directory with policy.json is complete)."""
  os.makedirs(out_dir, exist_ok=True)
  norm, pol, val = params
  mean, std = np.asarray(norm.mean, np.float32), np.asarray(norm.std, np.float32)
  if not normalize_observations:  # brax updates the statistics but does not apply them
    mean, std = np.zeros_like(mean), np.ones_like(std)
  arrays = {"normalizer/mean": mean, "normalizer/std": std,
            **learned.flatten_tree(pol, "policy"), **learned.flatten_tree(val, "value")}

  def w(tmp):
    with open(tmp, "wb") as f:
      np.savez(f, **arrays)
  results = _results()
  results.atomic_write(os.path.join(out_dir, learned.PARAMS_FILE), w)
  results.write_json(os.path.join(out_dir, learned.SPEC_FILE), spec)


def _spec(scenario, scenario_config, env_config, robot, cfg: TrainConfig, episode_length: int,
          backend: str, obs_size: int) -> dict:
  results = _results()
  return {
      "format": learned.FORMAT,
      "algo": "ppo",
      "trainer": "brax.training.agents.ppo.train.train",
      "observation": {
          "kind": learned.OBS_KIND, "size": obs_size, "obs_bins": cfg.obs_bins,
          "lidar_max": obs_lib.lidar_range(robot, cfg.obs_lidar_max),
          "lidar_scale": cfg.obs_lidar_scale,
          "layout": [f"lidar min-pooled bins of "
                     f"{'log(clip(range, range_min, lidar_max) / range_min) / log(lidar_max / range_min)' if cfg.obs_lidar_scale == 'log' else 'min(range, lidar_max) / lidar_max'}"
                     f" [0:{cfg.obs_bins}]",
                     "tanh(goal distance / 3 m)", "cos(goal bearing)", "sin(goal bearing)",
                     "v / v_max", "w / w_max", "min(range sensors, 1 m)"],
          "normalizer": "running mean / std (brax, welford)" if cfg.normalize_observations else "none",
      },
      "action": {"size": 2, "space": "[-1, 1]^2", "scale": [robot.v_max, robot.w_max],
                 "twist": "clip(a, -1, 1) * (v_max, w_max)", "deterministic": "tanh(mean)"},
      "robot": learned.robot_entry(robot),
      "network": {"policy_hidden": list(cfg.policy_layers), "value_hidden": list(cfg.value_layers),
                  "activation": cfg.activation, "distribution": "tanh_normal",
                  "normalize_observations": cfg.normalize_observations},
      # 0.0 - w, not -w: an off weight is recorded as 0.0, not -0.0
      "reward": {"progress_per_m": cfg.reward_progress, "contact_onset": 0.0 - cfg.reward_contact,
                 "success": cfg.reward_success, "turn_change_per_w_max": 0.0 - cfg.reward_turn_change,
                 "near_at_contact": 0.0 - cfg.reward_near, "near_margin_m": cfg.reward_near_margin,
                 "source": "NavEnv.step"},
      "training": {"scenario": scenario, "backend": backend, "episode_length": episode_length,
                   "scenario_config": struct.to_dict(scenario_config),
                   "env_config": struct.to_dict(env_config), **struct.to_dict(cfg)},
      "seed": cfg.seed,
      "versions": results.versions(),
  }


def train(scenario: str = "clutter", robot: str | None = None, num_timesteps: int = 1_000_000,
          out_dir: str = "results/train/ppo", sets: Iterable[str] | dict = (), seed: int = 0,
          backend: str = "planar", verbose: bool = True, **options) -> dict:
  """Trains a PPO policy and saves it in out_dir (see the module docstring).
  `options` are TrainConfig fields (num_envs, policy_hidden, learning_rate,
  ...). Returns {"out_dir", "rows" (progress), "wall_s", "steps", "make_policy",
  "params"} (make_policy and params as brax's train returns them)."""
  if isinstance(num_timesteps, bool) or not isinstance(num_timesteps, (int, np.integer)) or num_timesteps <= 0:
    raise ConfigError(f"--num-timesteps={num_timesteps}: must be a positive integer")
  cfg = make_config(num_timesteps=int(num_timesteps), seed=seed, **options)
  sc, ec = resolve_env(scenario, robot, sets, backend)
  spec_robot = robots.get(ec.robot, ec.robot_asset)
  struct.require(cfg.obs_lidar_max <= spec_robot.lidar.range_max,
                 f"train.obs_lidar_max={cfg.obs_lidar_max} is beyond robot {ec.robot}'s lidar "
                 f"range_max={spec_robot.lidar.range_max}")
  struct.require(spec_robot.lidar.num_rays % cfg.obs_bins == 0,
                 f"train.obs_bins={cfg.obs_bins} must divide robot {ec.robot}'s "
                 f"{spec_robot.lidar.num_rays} lidar rays")
  episode_length = cfg.episode_length or ec.num_control_steps
  import jax
  ndev = jax.local_device_count()
  struct.require(cfg.num_envs % ndev == 0,
                 f"train.num_envs={cfg.num_envs} must be a multiple of the {ndev} local devices")
  _results().prepare_out_dir(out_dir)
  os.makedirs(out_dir, exist_ok=True)

  from eval.train import brax_compat
  brax_compat.install()
  from brax.training.agents.ppo import networks as ppo_networks
  from brax.training.agents.ppo import train as ppo_train
  from flax import linen

  env = NavEnv(scenario, sc, ec, normalize_action=True, obs_bins=cfg.obs_bins,
               reward_weights=cfg.reward_weights, obs_lidar_max=cfg.obs_lidar_max,
               obs_lidar_scale=cfg.obs_lidar_scale)
  spec = _spec(scenario, sc, ec, spec_robot, cfg, episode_length, ec.backend, env.observation_size)
  header = {"scenario": scenario, "robot": ec.robot, "backend": ec.backend,
            "num_timesteps": cfg.num_timesteps, "seed": cfg.seed, "num_envs": cfg.num_envs,
            "episode_length": episode_length, "columns": list(COLUMNS)}
  prog = Progress(out_dir, cfg.num_eval_envs, header, verbose)
  factory = functools.partial(ppo_networks.make_ppo_networks,
                              policy_hidden_layer_sizes=cfg.policy_layers,
                              value_hidden_layer_sizes=cfg.value_layers,
                              activation=getattr(linen, cfg.activation))
  if verbose:
    print(f"batchnav train: ppo on {scenario} ({ec.robot}, {ec.backend}), {cfg.num_timesteps} steps, "
          f"{cfg.num_envs} envs, obs {env.observation_size}, episode {episode_length} steps -> {out_dir}",
          file=sys.stderr, flush=True)
  t0 = time.perf_counter()

  def checkpoint(step, _make_policy, params):
    # After every evaluation: the policy so far is saved (and loadable), so a
    # run stopped early keeps what it learned; the final save replaces it.
    spec["training"].update({"steps_done": int(step), "finished": False,
                             "wall_s": time.perf_counter() - t0})
    save_policy(out_dir, params, spec, cfg.normalize_observations)
    if cfg.keep_checkpoints:
      save_policy(checkpoint_dir(out_dir, step), params, spec, cfg.normalize_observations)

  make_policy, params, _ = ppo_train.train(
      environment=outcome_metrics_env(env), num_timesteps=cfg.num_timesteps,
      num_envs=cfg.num_envs, episode_length=episode_length, learning_rate=cfg.learning_rate,
      entropy_cost=cfg.entropy_cost, discounting=cfg.discounting, gae_lambda=cfg.gae_lambda,
      clipping_epsilon=cfg.clipping_epsilon, unroll_length=cfg.unroll_length,
      batch_size=cfg.batch_size, num_minibatches=cfg.num_minibatches,
      num_updates_per_batch=cfg.num_updates_per_batch, num_evals=cfg.num_evals,
      num_eval_envs=cfg.num_eval_envs, num_resets_per_eval=cfg.num_resets_per_eval,
      reward_scaling=cfg.reward_scaling, max_grad_norm=cfg.max_grad_norm or None,
      normalize_observations=cfg.normalize_observations, network_factory=factory,
      seed=cfg.seed, deterministic_eval=True, progress_fn=prog, policy_params_fn=checkpoint)
  wall = time.perf_counter() - t0
  steps = prog.rows[-1]["step"] if prog.rows else 0
  train_wall = prog.rows[-1]["train_walltime_s"] if prog.rows else None
  spec["training"].update({"steps_done": steps, "finished": True, "wall_s": wall, "train_walltime_s": train_wall,
                           "steps_per_s": steps / wall if wall > 0 else None})
  save_policy(out_dir, params, spec, cfg.normalize_observations)
  header.update(wall_s=wall, steps_done=steps, steps_per_s=steps / wall if wall > 0 else None)
  prog.header = header
  prog.write()
  plot_curve(prog.rows, os.path.join(out_dir, "learning_curve.png"),
             f"PPO on {scenario} ({ec.robot}, {ec.backend}), {cfg.num_envs} envs, seed {cfg.seed}")
  return {"out_dir": out_dir, "rows": prog.rows, "wall_s": wall, "steps": steps,
          "make_policy": make_policy, "params": params, "spec": spec}


# ---- command line -------------------------------------------------------------
def add_train_parser(subparsers) -> Any:
  """`batchnav train --algo ppo ...` on an argparse subparsers object."""
  p = subparsers.add_parser("train", help="train a learned baseline (brax PPO) and save it as a policy")
  p.add_argument("--algo", default="ppo", help="training algorithm (ppo)")
  p.add_argument("--scenario", default="clutter", help="scenario name (default clutter)")
  p.add_argument("--robot", default=None, help="robot preset (default turtlebot3_burger)")
  p.add_argument("--num-timesteps", type=int, default=1_000_000, help="environment steps (default 1e6)")
  p.add_argument("--out", default="results/train/ppo", help="output directory = the saved policy")
  p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                 help="override a scenario./env. field (repeatable)")
  p.add_argument("--seed", type=int, default=0, help="the training run's random seed (default 0)")
  p.add_argument("--backend", default="planar", help="planar (plain JAX, default) or mjx")
  p.add_argument("--num-envs", type=int, default=None, help="parallel environments (default 256)")
  p.add_argument("--hidden", default=None, help="policy hidden sizes, e.g. 64,64 (default 64,64)")
  p.add_argument("--value-hidden", default=None, help="value hidden sizes (default: as --hidden)")
  p.add_argument("--episode-length", type=int, default=None, help="control steps (default: the time limit)")
  fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
  for name in ("learning_rate", "batch_size", "num_minibatches", "unroll_length", "num_evals",
               "num_eval_envs", "num_resets_per_eval", "entropy_cost", "discounting", "obs_bins"):
    f = fields[name]
    p.add_argument("--" + name.replace("_", "-"), type=type(f.default), default=None,
                   help=f"{f.metadata['doc']} (default {f.default:g})")
  p.add_argument("--obs-lidar-max", type=float, default=None,
                 help="range [m] the observation's lidar is clipped to and divided by (default: range_max)")
  p.add_argument("--obs-lidar-scale", default=None, help="the observation's lidar scale: linear (default) or log")
  p.add_argument("--keep-checkpoints", action="store_true", default=None,
                 help="also keep the policy of every evaluation in OUT/checkpoints/step_N")
  for f in dataclasses.fields(RewardWeights):
    p.add_argument("--reward-" + f.name.replace("_", "-"), type=float, default=None,
                   help=f"reward weight: {f.metadata['doc']} (default {f.default:g})")
  p.add_argument("--quiet", action="store_true", help="no progress output")
  return p


_OPTIONS = ("num_envs", "episode_length", "learning_rate", "batch_size", "num_minibatches",
            "unroll_length", "num_evals", "num_eval_envs", "num_resets_per_eval", "entropy_cost",
            "discounting", "obs_bins", "obs_lidar_max", "obs_lidar_scale", "keep_checkpoints", *("reward_" + n for n in struct.field_names(RewardWeights)))


def options_from_args(a) -> dict:
  """TrainConfig options from parsed `batchnav train` arguments."""
  if a.algo not in ALGOS:
    raise ConfigError(f"--algo={a.algo!r}: unknown algorithm, one of {', '.join(ALGOS)}")
  if a.num_timesteps is None or a.num_timesteps <= 0:
    raise ConfigError(f"--num-timesteps={a.num_timesteps}: must be a positive integer")
  opts = {k: getattr(a, k) for k in _OPTIONS if getattr(a, k, None) is not None}
  if a.hidden is not None:
    opts["policy_hidden"] = ",".join(map(str, parse_hidden(a.hidden, "--hidden")))
    opts.setdefault("value_hidden", opts["policy_hidden"])
  if a.value_hidden is not None:
    opts["value_hidden"] = ",".join(map(str, parse_hidden(a.value_hidden, "--value-hidden")))
  return opts


def cmd_train(a) -> int:
  opts = options_from_args(a)
  out = train(a.scenario, a.robot, a.num_timesteps, a.out, a.sets, a.seed, a.backend,
              verbose=not a.quiet, **opts)
  last = out["rows"][-1] if out["rows"] else {}
  print(f"ppo on {a.scenario}: {out['steps']} steps in {out['wall_s']:.1f} s "
        f"({out['steps'] / max(out['wall_s'], 1e-9):.0f} steps/s incl. compile), last eval: return "
        f"{last.get('eval_reward', float('nan')):+.3f}, success {last.get('success_rate', float('nan')):.3f}")
  print(f"wrote {a.out} (policy: --policy ppo:{a.out})")
  return 0


__all__ = ["TrainConfig", "add_train_parser", "checkpoint_dir", "cmd_train", "make_config", "parse_hidden",
           "resolve_env", "train"]
