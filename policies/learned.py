"""Learned controllers: a policy trained with brax's PPO, loaded as a `Policy`.

A saved policy is a directory (written by `eval/train/ppo.py`):

  policy.json   observation / action spec, robot spec, network config,
                training config, seeds, package versions
  params.npz    float32 arrays named by their tree path:
                  normalizer/mean (obs_size,), normalizer/std (obs_size,)
                  policy/<flax path>  the policy MLP (e.g. policy/params/hidden_0/kernel)
                  value/<flax path>   the value MLP (kept for fine-tuning, unused here)

`load_ppo(path)` -> Policy, registered by `policies.get("ppo:PATH")`. Its act:

  x = flat_obs(obs)                               (obs_size,) NavEnv's flat observation
  logits = MLP((x - mean) / std)                  (4,) loc (2,), raw scale (2,)
  a = tanh(loc)                                   (2,) in (-1, 1): the mode of brax's
                                                  tanh-normal, make_inference_fn(deterministic=True)
  twist = clip(a, -1, 1) * (v_max, w_max)         (2,) m/s, rad/s, as NavEnv(normalize_action=True)

The MLP is brax's (flax Dense layers hidden_0..hidden_k, the activation after
every layer but the last, no layer norm), evaluated with each dense layer
summed in input order (`_dense`), so an episode's action does not depend on
the batch it runs in; it equals brax's own inference up to float32 rounding.
Params are a `PPOParams` pytree (normalizer mean / std and the flattened policy
weights: a sweep or vmap can batch them); memory is a dummy int32. `check`
refuses a robot whose lidar, range sensors or limits differ from the training
robot's (`check_compatible`), in one line.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import os
import types
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_env import robots, struct
from mjx_env.observation import LIDAR_SCALES
from mjx_env.env import NavEnv, Observation
from mjx_env.robots import RobotSpec
from mjx_env.struct import ConfigError
from policies.base import Policy

FORMAT = "batchnav.ppo/1"
SPEC_FILE = "policy.json"
PARAMS_FILE = "params.npz"
OBS_KIND = "navenv_flat_obs/1"   # the layout of flat_obs below
ACTIVATIONS = ("swish", "relu", "tanh", "elu", "gelu")

P, S = struct.param, struct.static


@struct.dataclass
class PPOParams:
  """A trained policy's parameters (all float32 arrays)."""
  obs_mean: Any = P(None, doc="observation normalizer mean (obs_size,)")
  obs_std: Any = P(None, doc="observation normalizer std (obs_size,)")
  weights: Any = P(None, doc="policy MLP weights, flattened (num_weights,)")
  obs_size: int = S(0, doc="observation size")
  num_weights: int = S(0, doc="policy weight count")

  def check(self, prefix="policy."):
    for name, n in (("obs_mean", self.obs_size), ("obs_std", self.obs_size),
                    ("weights", self.num_weights)):
      v = getattr(self, name)
      shape = getattr(v, "shape", None)
      struct.require(shape == (n,), f"{prefix}{name}: expected an array of shape ({n},), got "
                                    f"{shape if shape is not None else type(v).__name__}")


def flat_obs(obs: Observation, robot: RobotSpec, obs_bins: int, lidar_max: float = 0.0,
             lidar_scale: str = "linear") -> jax.Array:
  """The training observation (obs_bins + 5 + num_ranges,) float32, computed by
  the environment's own function (mjx_env.observation.flat; NavEnv._flat_obs in
  earlier versions, which reads only the robot spec and obs_bins):
  [min-pooled lidar bins, each ray clipped to lidar_max (0: range_max) and
  divided by it, or its log scale (obs_bins), tanh(goal distance / 3 m),
  cos(goal bearing), sin(goal bearing), v / v_max, w / w_max, min(ranges, 1 m)],
  the goal taken in the odometry frame."""
  try:
    from mjx_env.observation import flat
  except ImportError:  # pragma: no cover - before mjx_env/observation.py
    return NavEnv._flat_obs(types.SimpleNamespace(robot=robot, obs_bins=obs_bins), obs)
  return flat(obs, robot, obs_bins, lidar_max, lidar_scale)


def robot_entry(robot: RobotSpec) -> dict:
  """What a policy depends on in its robot: policy.json's "robot" object."""
  return {"name": robot.name, "lidar_num_rays": robot.lidar.num_rays,
          "lidar_range_max": float(robot.lidar.range_max),
          "lidar_angle_min": float(robot.lidar.angle_min),
          "num_ranges": robot.num_ranges,
          "range_names": list(robot.ranges.names) if robot.ranges is not None else [],
          "v_max": float(robot.v_max), "w_max": float(robot.w_max)}


def check_compatible(policy_json: dict, robot_spec: RobotSpec) -> None:
  """Raises ConfigError (one line) when the policy was trained for another
  robot, lidar layout, range-sensor set, speed limits or observation spec."""
  where = policy_json.get("path", "the policy")
  obs = policy_json.get("observation", {})
  struct.require(policy_json.get("format") == FORMAT and obs.get("kind") == OBS_KIND,
                 f"policy {where}: format {policy_json.get('format')!r} / observation "
                 f"{obs.get('kind')!r}, this version reads {FORMAT!r} / {OBS_KIND!r}")
  want = policy_json.get("robot", {})
  have = robot_entry(robot_spec)
  for key in ("name", "lidar_num_rays", "lidar_range_max", "lidar_angle_min", "num_ranges",
              "range_names", "v_max", "w_max"):
    a, b = want.get(key), have[key]
    same = (abs(a - b) <= 1e-6 * max(1.0, abs(b)) if isinstance(b, float) and isinstance(a, (int, float))
            else a == b)
    struct.require(same, f"policy {where} was trained for robot={want.get('name')!r} with "
                         f"{key}={a!r}; robot={robot_spec.name!r} has {key}={b!r}")
  bins = obs.get("obs_bins")
  size = obs.get("size")
  struct.require(isinstance(bins, int) and bins >= 1 and robot_spec.lidar.num_rays % bins == 0,
                 f"policy {where}: observation obs_bins={bins!r} does not divide the "
                 f"{robot_spec.lidar.num_rays} lidar rays")
  top = obs.get("lidar_max", robot_spec.lidar.range_max)   # absent: policies before the option
  struct.require(isinstance(top, (int, float)) and 0 < top <= robot_spec.lidar.range_max + 1e-6,
                 f"policy {where}: observation lidar_max={top!r} must be in (0, "
                 f"{robot_spec.lidar.range_max}] (the lidar's range_max)")
  scale = obs.get("lidar_scale", "linear")
  struct.require(scale in LIDAR_SCALES,
                 f"policy {where}: observation lidar_scale={scale!r}, this version reads one of "
                 f"{', '.join(LIDAR_SCALES)}")
  struct.require(size == bins + 5 + robot_spec.num_ranges,
                 f"policy {where}: observation size={size!r}, expected obs_bins + 5 + "
                 f"num_ranges = {bins + 5 + robot_spec.num_ranges}")


def flatten_tree(tree, prefix: str) -> dict[str, np.ndarray]:
  """{"prefix/a/b": array} for a nested dict / flax tree (params.npz keys)."""
  out = {}
  for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
    parts = [str(getattr(k, "key", getattr(k, "name", getattr(k, "idx", k)))) for k in path]
    out["/".join([prefix] + parts)] = np.asarray(leaf)
  return out


def fill_tree(template, arrays: dict, prefix: str, where: str):
  """template with each leaf replaced by arrays["prefix/..."] (shapes checked)."""
  flat = flatten_tree(template, prefix)
  leaves = []
  for key, ref in flat.items():
    if key not in arrays:
      raise ConfigError(f"policy {where}: {PARAMS_FILE} has no {key!r}")
    a = np.asarray(arrays[key])
    if a.shape != ref.shape:
      raise ConfigError(f"policy {where}: {PARAMS_FILE} {key!r} has shape {a.shape}, the network "
                        f"in {SPEC_FILE} needs {ref.shape}")
    leaves.append(a.astype(ref.dtype))
  return jax.tree.unflatten(jax.tree.structure(template), leaves)


def make_networks(obs_size: int, network: dict):
  """brax's PPO networks for a policy.json "network" object."""
  from brax.training.acme import running_statistics
  from brax.training.agents.ppo import networks as ppo_networks
  return ppo_networks.make_ppo_networks(
      obs_size, 2, preprocess_observations_fn=running_statistics.normalize,
      policy_hidden_layer_sizes=tuple(network["policy_hidden"]),
      value_hidden_layer_sizes=tuple(network["value_hidden"]),
      activation=_activation(network.get("activation", "swish")))


def _activation(name: str):
  from flax import linen
  if name not in ACTIVATIONS:
    raise ConfigError(f"network.activation={name!r}: must be one of {', '.join(ACTIVATIONS)}")
  return getattr(linen, name)


def _dense(x: jax.Array, kernel: jax.Array, bias: jax.Array) -> jax.Array:
  """x (n,) @ kernel (n, m) + bias, summed in input order as an explicit chain:
  XLA's dot (and reduce) round differently for different batch sizes on CPU
  (seen: 1 vs 3 rows differ by 1e-6), so a batched evaluation would not give
  each episode the action it gets alone. Under vmap this stays elementwise."""
  acc = x[..., 0, None] * kernel[0]
  for i in range(1, kernel.shape[0]):
    acc = acc + x[..., i, None] * kernel[i]
  return acc + bias


def read_spec(path: str) -> dict:
  f = os.path.join(path, SPEC_FILE)
  if not os.path.isdir(path):
    raise ConfigError(f"policy ppo:{path}: no such directory")
  if not os.path.isfile(f):
    raise ConfigError(f"policy ppo:{path}: no {SPEC_FILE} there (not a saved policy)")
  try:
    with open(f) as fh:
      spec = json.load(fh)
  except (OSError, ValueError) as e:
    raise ConfigError(f"policy ppo:{path}: cannot read {SPEC_FILE} ({str(e).splitlines()[0]})") from None
  return {**spec, "path": path}


@dataclasses.dataclass(frozen=True, eq=False)
class LearnedPolicy(Policy):
  """A Policy that also knows the robot it was trained for."""
  spec_json: str = "{}"
  mean_action: Callable | None = None   # (params, flat obs (obs_size,)) -> (2,) in (-1, 1)

  @property
  def spec(self) -> dict:
    return json.loads(self.spec_json)

  def check(self, params, robot: RobotSpec | None = None, prefix="policy.") -> None:
    super().check(params, robot, prefix)
    if robot is not None:
      check_compatible(self.spec, robot)


def build(spec: dict, obs_mean, obs_std, policy_params, name: str = "ppo") -> LearnedPolicy:
  """A Policy from in-memory parts: the policy.json dict (observation, robot,
  network), the normalizer mean / std (obs_size,) and brax's policy params."""
  from jax.flatten_util import ravel_pytree
  obs = spec["observation"]
  size, bins = int(obs["size"]), int(obs["obs_bins"])
  lidar_max = float(obs.get("lidar_max", 0.0))   # absent: range_max
  lidar_scale = obs.get("lidar_scale", "linear")
  rob = spec["robot"]
  robot = robots.get(rob["name"])
  flat, unravel = ravel_pytree(jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), policy_params))
  defaults = PPOParams(obs_mean=np.asarray(obs_mean, np.float32), obs_std=np.asarray(obs_std, np.float32),
                       weights=np.asarray(flat, np.float32), obs_size=size, num_weights=int(flat.shape[0]))
  scale = np.asarray([rob["v_max"], rob["w_max"]], np.float32)

  layers = [f"hidden_{i}" for i in range(len(spec["network"]["policy_hidden"]) + 1)]
  activation = _activation(spec["network"].get("activation", "swish"))

  def mean_action(params: PPOParams, x: jax.Array) -> jax.Array:
    """brax's deterministic action tanh(loc) in (-1, 1)^2 for one flat observation x (obs_size,)."""
    net = unravel(params.weights)["params"]
    h = (x - params.obs_mean) / params.obs_std          # running_statistics.normalize
    for i, layer in enumerate(layers):
      h = _dense(h, net[layer]["kernel"], net[layer]["bias"])
      if i < len(layers) - 1:
        h = activation(h)
    return jnp.tanh(h[:2])                              # NormalTanhDistribution.mode: tanh(loc)

  def init(params):
    del params
    return jnp.zeros((), jnp.int32)

  def act(params, memory, o: Observation):
    a = mean_action(params, flat_obs(o, robot, bins, lidar_max, lidar_scale))
    return jnp.clip(a, -1.0, 1.0) * jnp.asarray(scale), memory

  pol = LearnedPolicy(
      name=name, params_cls=PPOParams, default_params=lambda _robot: defaults, init=init, act=act,
      description=f"PPO policy (brax) trained on {spec.get('training', {}).get('scenario', '?')} "
                  f"for {rob['name']}",
      needs_ranges=rob.get("num_ranges", 0) > 0,
      spec_json=json.dumps(spec, default=str), mean_action=mean_action)
  return pol


@functools.lru_cache(maxsize=32)
def _load(path: str, mtime: float, name: str) -> LearnedPolicy:
  del mtime
  spec = read_spec(path)
  f = os.path.join(path, PARAMS_FILE)
  if not os.path.isfile(f):
    raise ConfigError(f"policy ppo:{path}: no {PARAMS_FILE} there")
  with np.load(f) as z:
    arrays = {k: z[k] for k in z.files}
  check_compatible(spec, robots.get(spec.get("robot", {}).get("name", "?")))
  size = int(spec["observation"]["size"])
  nets = make_networks(size, spec["network"])
  template = nets.policy_network.init(jax.random.PRNGKey(0))
  policy_params = fill_tree(template, arrays, "policy", f"ppo:{path}")
  for key in ("normalizer/mean", "normalizer/std"):
    if key not in arrays or np.shape(arrays[key]) != (size,):
      raise ConfigError(f"policy ppo:{path}: {PARAMS_FILE} {key!r} missing or not of shape ({size},)")
  return build(spec, arrays["normalizer/mean"], arrays["normalizer/std"], policy_params, name)


def load_ppo(path: str, name: str | None = None) -> LearnedPolicy:
  """The saved policy in directory `path` (see the module docstring). A
  missing or malformed directory is a ConfigError (one line)."""
  path = os.path.normpath(str(path))
  f = os.path.join(path, SPEC_FILE)
  mtime = os.path.getmtime(f) if os.path.isfile(f) else 0.0
  return _load(path, mtime, name or f"ppo:{path}")
