"""Trained policies as artefacts: written by every run, loaded without its trainer.

A finished run writes, per row (seed, or grid point and seed), a directory
``<run dir>/policies/<run>/seed=<s>[,<field>=<value>...]/`` holding

- ``policy.json``: ``format`` (:data:`FORMAT`), the network config, ``normalize_obs``,
  ``obs_size``, the env's action bounds ``action_low`` / ``action_high``, and what the policy
  is: ``env``, ``run``, ``ids``, ``seed``, ``grid_point``, ``update``;
- ``params.msgpack``: the agent's parameters (actor-critic weights and the observation
  normaliser's statistics) as ``flax.serialization`` msgpack of their state dict;
- ``policy.jax_export``: the deterministic policy as a serialized ``jax.export`` program
  (StableHLO, the weights inside, a symbolic batch dimension): another JAX program runs it
  with :func:`load_exported` (jax alone; this project need not be installed).

The deterministic action is the trainers' evaluation action: the Gaussian's mean, clipped
to ``[-1, 1]`` and mapped affinely onto ``[action_low, action_high]`` (the identity on
Brax, whose bounds are ``[-1, 1]``). :func:`load_policy` rebuilds it; it imports neither
Brax nor Gymnasium nor envpool.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from cimppo_jax.ppo.agent import AgentParams, act, init_agent
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.runs.configio import config_from_dict, config_to_dict

#: The version of the format above; a reader refuses another.
FORMAT = "cimppo-policy/1"
POLICY_DIR = "policies"
EXPORT_FILE = "policy.jax_export"


@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """What acting needs besides the weights: the network, the normaliser switch, the sizes
    and the env's action bounds."""

    network: NetworkConfig
    normalize_obs: bool
    obs_size: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]

    @property
    def action_dim(self) -> int:
        return len(self.action_low)


def env_action(action, low, high):
    """A policy action clipped to ``[-1, 1]`` and mapped onto the env's ``[low, high]``."""
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    return low + (jnp.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (high - low)


def policy_action(spec: PolicySpec, params: AgentParams, obs, key=None, deterministic=True):
    """The env action of raw observations ``obs [..., obs_size]`` (sampled when not
    ``deterministic``, from ``key``)."""
    network = spec.network.make(spec.action_dim)
    action, _ = act(network, params, obs, key, spec.normalize_obs, deterministic=deterministic)
    return env_action(action, spec.action_low, spec.action_high)


def _label(seed: int, point: dict) -> str:
    return ",".join([f"seed={seed}", *(f"{k}={v:g}" for k, v in point.items())])


def _template(spec: PolicySpec) -> AgentParams:
    network = spec.network.make(spec.action_dim)
    return init_agent(network, spec.obs_size, jax.random.PRNGKey(0))


def export_policy(spec: PolicySpec, params: AgentParams) -> bytes:
    """The deterministic policy as serialized ``jax.export`` bytes (batch ``[b, obs_size]``)."""
    (b,) = jax.export.symbolic_shape("b")
    fn = jax.jit(lambda obs: policy_action(spec, params, obs))
    exported = jax.export.export(fn)(jax.ShapeDtypeStruct((b, spec.obs_size), jnp.float32))
    return bytes(exported.serialize())


def write_policy(directory, spec: PolicySpec, params: AgentParams, info: dict) -> str:
    """Writes one policy directory (atomically: a finished one or the previous one)."""
    directory = os.fspath(directory)
    tmp = directory + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    params = jax.tree.map(np.asarray, params)
    record = {
        "format": FORMAT,
        "network": config_to_dict(spec.network),
        "normalize_obs": bool(spec.normalize_obs),
        "obs_size": int(spec.obs_size),
        "action_low": [float(x) for x in spec.action_low],
        "action_high": [float(x) for x in spec.action_high],
        **info,
    }
    with open(os.path.join(tmp, "params.msgpack"), "wb") as f:
        f.write(serialization.to_bytes(params))
    with open(os.path.join(tmp, EXPORT_FILE), "wb") as f:
        f.write(export_policy(spec, params))
    with open(os.path.join(tmp, "policy.json"), "w") as f:
        json.dump(record, f, indent=2)
    old = directory + ".old"
    if os.path.exists(directory):
        shutil.rmtree(old, ignore_errors=True)
        os.replace(directory, old)
    os.replace(tmp, directory)
    shutil.rmtree(old, ignore_errors=True)
    return directory


def write_policies(
    out_dir, run: str, spec: PolicySpec, params: AgentParams, seeds, columns, info
) -> list[str]:
    """One policy per row of the row-stacked ``params``: row ``i`` has ``seeds[i]`` and the
    grid point ``{field: columns[field][i]}``. ``info`` goes into every ``policy.json``."""
    points = [
        {k: float(np.asarray(v)[i]) for k, v in (columns or {}).items()} for i in range(len(seeds))
    ]
    labels = [_label(int(s), p) for s, p in zip(seeds, points, strict=True)]
    if len(set(labels)) != len(labels):
        raise ValueError(f"rows must differ in seed or grid point, got {labels}")
    paths = []
    for i, seed in enumerate(seeds):
        point = points[i]
        row = jax.tree.map(lambda x, i=i: np.asarray(x)[i], params)
        path = os.path.join(os.fspath(out_dir), POLICY_DIR, run, labels[i])
        env = info.get("ids", {}).get("env", "")
        meta = {"env": env, **info, "run": run, "seed": int(seed), "grid_point": point}
        paths.append(write_policy(path, spec, row, meta))
    return paths


@dataclasses.dataclass(frozen=True)
class Policy:
    """A loaded policy: ``act(obs)`` for one observation, ``act_batch(obs)`` for ``[N, ...]``.

    Attributes:
      spec: the :class:`PolicySpec`.
      params: the agent's parameters.
      info: the rest of ``policy.json`` (env, run, seed, grid point, update, ...).
      path: its directory.
    """

    spec: PolicySpec
    params: AgentParams
    info: dict
    path: str

    def act(self, obs, deterministic: bool = True, key=None):
        """The env action ``[action_dim]`` for one raw observation ``[obs_size]``."""
        return _act(self.spec, self.params, jnp.asarray(obs, jnp.float32)[None], key,
                    deterministic)[0]  # fmt: skip

    def act_batch(self, obs, deterministic: bool = True, key=None):
        """Env actions ``[N, action_dim]`` for raw observations ``[N, obs_size]``."""
        return _act(self.spec, self.params, jnp.asarray(obs, jnp.float32), key, deterministic)


def _act(spec, params, obs, key, deterministic):
    if not deterministic and key is None:
        raise ValueError("a sampled action needs a PRNG key: act(obs, deterministic=False, key=k)")
    return _act_static(spec, bool(deterministic))(params, obs, key)


@functools.cache  # one jitted act per (spec, deterministic)
def _act_static(spec: PolicySpec, deterministic: bool):
    return jax.jit(lambda p, o, k: policy_action(spec, p, o, k, deterministic))


def read_policy(path) -> Policy:
    """The :class:`Policy` in directory ``path`` (one written by :func:`write_policy`)."""
    path = os.fspath(path)
    with open(os.path.join(path, "policy.json")) as f:
        record = json.load(f)
    if record.get("format") != FORMAT:
        raise ValueError(f"{path}: format {record.get('format')!r}, this reader knows {FORMAT!r}")
    spec = PolicySpec(
        network=config_from_dict(NetworkConfig, record.pop("network")),
        normalize_obs=bool(record.pop("normalize_obs")),
        obs_size=int(record.pop("obs_size")),
        action_low=tuple(record.pop("action_low")),
        action_high=tuple(record.pop("action_high")),
    )
    with open(os.path.join(path, "params.msgpack"), "rb") as f:
        params = serialization.from_bytes(_template(spec), f.read())
    return Policy(spec, jax.tree.map(jnp.asarray, params), record, path)


def policy_paths(run_dir) -> list[str]:
    """Every policy directory of a run directory, sorted."""
    root = os.path.join(os.fspath(run_dir), POLICY_DIR)
    if not os.path.isdir(root):
        return []
    return sorted(
        os.path.join(root, run, row)
        for run in os.listdir(root)
        if os.path.isdir(os.path.join(root, run))
        for row in os.listdir(os.path.join(root, run))
        if os.path.exists(os.path.join(root, run, row, "policy.json"))
    )


def load_policy(run_dir, seed: int = 0, run: str | None = None, **grid_point) -> Policy:
    """The trained policy of ``seed`` (and, in a grid, the point ``field=value``) in a run
    directory; ``run`` names the run when the directory holds several (a sweep's cells).

    Example::

        policy = load_policy("runs/sweep-x", seed=0, alpha=0.5)
        action = policy.act(obs)  # deterministic, in the env's action bounds
    """
    found = []
    for path in policy_paths(run_dir):
        with open(os.path.join(path, "policy.json")) as f:
            info = json.load(f)
        found.append((path, info))
    if not found:
        raise FileNotFoundError(f"{os.fspath(run_dir)!r} holds no policies ({POLICY_DIR}/)")
    runs = sorted({info["run"] for _, info in found})
    if run is None and len(runs) > 1:
        raise ValueError(f"{os.fspath(run_dir)!r} holds several runs; pass run= one of {runs}")
    if run is not None and run not in runs:
        raise ValueError(f"invalid run {run!r}; valid choices are {runs}")
    run = run or runs[0]
    mine = [(p, i) for p, i in found if i["run"] == run]
    wanted = {k: float(v) for k, v in grid_point.items()}
    hits = [
        p
        for p, i in mine
        if i["seed"] == int(seed) and all(i["grid_point"].get(k) == v for k, v in wanted.items())
    ]
    if len(hits) != 1:
        rows = [_label(i["seed"], i["grid_point"]) for _, i in mine]
        what = "no policy" if not hits else "several policies (name the grid point)"
        raise ValueError(f"{what} for seed={seed} {wanted or ''} in run {run!r}; rows: {rows}")
    return read_policy(hits[0])


def load_exported(path):
    """The deterministic policy of a ``policy.jax_export`` file (or its directory) as a
    function ``obs [N, obs_size] -> actions [N, action_dim]``; needs only jax."""
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, EXPORT_FILE)
    with open(path, "rb") as f:
        exported = jax.export.deserialize(bytearray(f.read()))
    return exported.call
