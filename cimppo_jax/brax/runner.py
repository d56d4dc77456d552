"""Runs the fused Brax trainer from Python: seeds vmapped, in compiled chunks.

The training step is :func:`cimppo_jax.brax.trainer.make_train_step`;
:class:`BraxBackend` hands it to the host loop (progress, logging, evaluation, checkpoints,
resume) of :func:`cimppo_jax.runs.loop.run_loop`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from cimppo_jax.brax.mesh import (
    check_divides,
    make_mesh,
    replicated,
    seed_sharding,
    to_host,
    train_state_sharding,
)
from cimppo_jax.brax.trainer import (
    TrainConfig,
    env_args,
    init_train_state,
    make_env,
    make_eval_env,
    make_evaluate,
    make_train_step,
    observation_size,
)
from cimppo_jax.compat import training_jit
from cimppo_jax.penalties.cim import frozen_hint
from cimppo_jax.policy import PolicySpec
from cimppo_jax.ppo.rows import (
    GUARDED_METRICS,
    PROGRESS_METRIC,
    default_ids,
    grid_rows,
    map_rows,
    seed_keys,
)
from cimppo_jax.runs.backend import BackendDefaults
from cimppo_jax.runs.configio import config_to_dict
from cimppo_jax.runs.loop import RunOptions, RunResult, run_loop

EVAL_KEY_SALT = 0x0E7A1

_fold = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(0, None)))


def make_chunk(config: TrainConfig):
    """``chunk(state, hparams, k) -> (state, metrics[k])``: ``k`` training steps in a scan."""
    train_step = make_train_step(config)

    def chunk(state, hparams, length):
        state, metrics = jax.lax.scan(
            lambda s, _: train_step(s, hparams), state, None, length=length
        )
        return strong_types(state), metrics

    return chunk


def strong_types(tree):
    """``tree`` with every weakly typed leaf made strong, dtype unchanged.

    Brax's env step returns weakly typed ``done``/``info`` leaves; a chunk's output state
    would then differ in type from the state it was given, and the second chunk call would
    compile the whole program again.
    """
    return jax.tree.map(lambda x: jax.lax.convert_element_type(x, x.dtype), tree)


_PROGRAMS: dict = {}


def _programs(config: TrainConfig, num_seeds: int, mesh, placement: str, stacked: bool = False):
    # Jitted, seed-vmapped programs with their inputs and outputs placed on ``mesh``, shared
    # by every run of the same static settings, seed count and mesh in a process: the
    # traced hyper-parameters are arguments of the programs, so runs that differ only in
    # them (a resume, another alpha) reuse what the first one compiled. The pytree
    # structure of a config holds exactly its static fields.
    key = (jax.tree.structure(config), num_seeds, mesh, placement, stacked)
    if key not in _PROGRAMS:
        _PROGRAMS[key] = _build_programs(config, num_seeds, mesh, placement, stacked)
    return _PROGRAMS[key]


def _build_programs(config, num_seeds, mesh, placement, stacked):
    # Build (and cache) the envs outside any trace, so their arrays are plain host-local
    # constants, never arrays placed on a multi-process mesh.
    make_env(*env_args(config))
    make_eval_env(*env_args(config))
    # ``stacked``: the hyper-parameters have a row axis too (a grid, see ppo/grid.py).
    hp_axis = 0 if stacked else None

    def init_one(key, hparams):
        return init_train_state(config.replace(hparams=hparams), key)

    def init(keys, hparams):  # rows one after another: no batched QR (ppo/rows.py)
        return map_rows(init_one, keys, hparams, stacked)

    keys = jax.ShapeDtypeStruct((num_seeds, 2), jnp.uint32)
    hp_shapes = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct((num_seeds,) if stacked else (), jnp.float32),
        config.hparams,
    )
    if mesh.size == 1:  # every sharding is the one device's: no need to trace init twice
        state_sharding = replicated(mesh)
    else:
        state = jax.eval_shape(init, keys, hp_shapes)
        state_sharding = train_state_sharding(state, mesh, placement)
    per_seed = seed_sharding(mesh, placement)
    init = training_jit(init, out_shardings=state_sharding)
    chunk = make_chunk(config)
    hp_sharding = per_seed if stacked else replicated(mesh)

    @functools.cache
    def chunk_of(length):
        return training_jit(
            jax.vmap(functools.partial(chunk, length=length), in_axes=(0, hp_axis)),
            in_shardings=(state_sharding, hp_sharding),
            out_shardings=(state_sharding, per_seed),
        )

    return init, chunk_of, _evaluation(config, mesh, placement)


_EVALUATIONS: dict = {}


def _evaluation(config: TrainConfig, mesh, placement: str):
    # The evaluation reads the env, the network and the episode settings only, so every
    # penalty and hyper-parameter of a sweep shares one program (each run compiled its own).
    key = (
        env_args(config),
        config.ppo.network,
        config.ppo.normalize_obs,
        config.num_eval_episodes,
        mesh,
        placement,
    )
    if key not in _EVALUATIONS:
        per_seed = seed_sharding(mesh, placement)
        _EVALUATIONS[key] = training_jit(jax.vmap(make_evaluate(config)), out_shardings=per_seed)
    return _EVALUATIONS[key]


class BraxBackend(BackendDefaults):
    """:class:`~cimppo_jax.runs.backend.Backend` of the fused Brax trainer.

    ``len(seeds)`` seeds of ``config`` are vmapped into one program; each chunk of ``k``
    updates is one compiled call (cached per config and ``k``). ``ids`` defaults to
    :func:`default_ids`. Evaluation after update ``u`` uses keys folded from the seeds'
    keys and ``u``, so it is the same in a resumed run.

    ``grid`` (optional, ``{name: values}`` over traced hyper-parameters, e.g.
    ``{"alpha": [0.1, 1, 10]}``) trains every grid point x seed as one more row of the same
    program (:mod:`cimppo_jax.ppo.grid`): rows are point-major, a row's seed key is its
    seed's (common random numbers across points), and every row's metrics carry the
    point's values as columns.

    ``devices`` (default: every device of the process, or of the job when several
    processes run) and ``placement`` spread the program over a mesh
    (:mod:`cimppo_jax.brax.mesh`): ``"envs"`` splits each seed's environments,
    ``"seeds"`` splits the seeds. The results do not depend on either, beyond float
    summation order, so a checkpoint resumes under another device count.
    """

    guarded_metrics = GUARDED_METRICS
    progress_metric = PROGRESS_METRIC

    def __init__(
        self, config: TrainConfig, seeds=(0,), ids=None, devices=None, placement="envs", grid=None
    ):
        if not isinstance(config, TrainConfig):
            raise ValueError(f"config must be a TrainConfig, got {type(config).__name__}")
        self.config = config
        rows = grid_rows(config.hparams, seeds, grid)
        self.grid_columns, self.seeds, self._hparams = rows.columns, rows.seeds, rows.hparams
        points = rows.points
        self.ids = dict(ids) if ids else default_ids(config)
        self.num_updates = config.num_updates
        self.steps_per_update = config.steps_per_update
        # The resolved settings, stored with every checkpoint and checked on resume.
        self.meta = {"backend": "brax", "config": config_to_dict(config), "grid": points}
        self.frozen_hint = frozen_hint(config.hparams.penalty)
        self.mesh = make_mesh(devices)
        check_divides(placement, len(self.seeds), config.num_envs, self.mesh.size)
        # Host (NumPy) keys: the same in every process of a multi-process job.
        self._keys = np.asarray(seed_keys(self.seeds))
        self.writes_logs = jax.process_index() == 0
        programs = _programs(config, len(self.seeds), self.mesh, placement, rows.stacked)
        self._init, self._chunk_of, self._evaluate = programs

    def init_state(self):
        return self._init(self._keys, self._hparams)

    def precompile(self, chunk_lengths=()) -> None:
        """Compiles this run's programs without running them: the evaluation (shared by
        every penalty, so first), init, and a chunk of each length in ``chunk_lengths``;
        a run of the same config, seeds and mesh then compiles none of them again.

        Safe to call from another thread while a run trains (the sweep compiles its next
        run this way, on a core the current one leaves idle)."""
        keys = jax.ShapeDtypeStruct(self._keys.shape, self._keys.dtype)
        state = jax.eval_shape(self._init, keys, self._hparams)
        _fold(self._keys, EVAL_KEY_SALT)  # the evaluation keys' one small program
        self._evaluate.lower(state.learner.params, keys).compile()
        self._init.lower(keys, self._hparams).compile()
        for k in sorted(set(chunk_lengths)):
            self._chunk_of(k).lower(state, self._hparams).compile()

    def advance(self, state, k):
        state, metrics = self._chunk_of(k)(state, self._hparams)
        metrics = to_host(metrics)
        for name, values in self.grid_columns.items():  # a column per swept field
            metrics[name] = np.repeat(values[:, None], k, axis=1)
        return state, metrics

    def evaluate(self, state, update):
        keys = np.asarray(_fold(self._keys, EVAL_KEY_SALT + update))
        return to_host(self._evaluate(state.learner.params, keys))

    def params_of(self, state):
        params = state.learner.params
        return params if jax.process_count() == 1 else to_host(params)

    def policy_spec(self) -> PolicySpec:
        """What a policy file of this run needs besides the weights (:mod:`cimppo_jax.policy`):
        Brax actions are clipped to ``[-1, 1]``, its bounds."""
        env = make_env(*env_args(self.config))
        ones = (1.0,) * env.action_size
        ppo = self.config.ppo
        return PolicySpec(
            ppo.network, ppo.normalize_obs, observation_size(env), tuple(-x for x in ones), ones
        )

    def close(self):
        pass  # the compiled programs stay cached for the next run of this config


def run_brax(
    config: TrainConfig,
    seeds=(0,),
    *,
    out_dir,
    ids=None,
    resume: bool = False,
    options: RunOptions | None = None,
    loggers=None,
    devices: int | None = None,
    placement: str = "envs",
    grid=None,
) -> RunResult:
    """Trains ``len(seeds)`` seeds of ``config`` in one program, logging to ``out_dir``.

    Rows go to ``loggers`` (default: ``out_dir/metrics.csv`` and ``metrics.jsonl``, see
    :mod:`cimppo_jax.runs.loggers`), checkpoints to
    ``out_dir/checkpoints/<env>_<penalty>_<kernel>`` (the values of ``ids``, which
    defaults to the config's env, penalty and kernel). ``devices`` and ``placement``: see
    :class:`BraxBackend`.
    """
    backend = BraxBackend(config, seeds, ids=ids, devices=devices, placement=placement, grid=grid)
    return run_loop(backend, out_dir=out_dir, resume=resume, options=options, loggers=loggers)
