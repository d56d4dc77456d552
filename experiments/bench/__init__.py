"""Throughput benchmark: the fused trainer against Brax's PPO, its limits, its scaling.

Usage::

    python -m experiments.bench --quick --out runs/bench_quick     # 2-core CPU, < 10 min
    python -m experiments.bench --full --out runs/bench_full       # a GPU
    python -m experiments.bench --quick --sections fused,limits    # some sections only
    python -m experiments.bench --from-json runs/bench_quick/bench.json  # re-render only

Writes ``DIR/bench.json`` (after every section, so a partial run keeps what it measured)
and the generated tables of ``docs/BENCHMARKS.md`` (between its markers; ``--no-doc``
skips it). Sections, one module each:

``fused`` (:mod:`.fused`)
    Our fused trainer (:func:`cimppo_jax.brax.trainer.make_train_step`) against Brax's
    ``brax.training.agents.ppo.train`` at identical settings, with the clip penalty; then
    our kl and cim penalties against our clip. Brax's trainer runs through
    :mod:`.brax_reference`, which holds the shims it needs on current jax.
``limits`` (:mod:`.limits`)
    Rollout alone (env step + policy forward) and the update alone, at the same sizes: how
    close training gets to the rollout rate, the split of a training step, and the update's
    matmul FLOP/s against this machine's measured ``jnp.dot`` rate.
``scaling`` (:mod:`.scaling`)
    Steps/s and memory as ``num_envs`` grows; 1, 4, 16 seeds vmapped in one program
    against the same seeds one after another.
``host`` (:mod:`.host`)
    The Gymnasium host adapter (:mod:`cimppo_jax.gym`) against its raw vector env.
``backends`` (:mod:`.backends`)
    Brax's physics backends (``generalized``, ``positional``, ``mjx``): env stepping and
    compile time for every env of the Brax presets.
``devices`` (:mod:`.devices`)
    The fused train step on 1, 2, 4 forced CPU host devices, one subprocess per count.
``update`` (:mod:`.update`)
    The PPO update alone at each preset's shapes (Brax ``inverted_pendulum``, the envpool
    ``tuned`` Box2D presets with one row and a 16-row grid) on synthetic batches: one
    update, one Adam step, its FLOP floor at the ``jnp.dot`` rate and the env's time for
    the batch; envpool BipedalWalker's training chunk against raw stepping.

Each section is a :class:`.section.Section`: a ``measure`` function that returns its
results, a ``report`` function that describes its tables declaratively
(:mod:`.table`: columns of header, key or function, format) from those results, and its
targets. :mod:`.report` renders the document; :mod:`.cli` lists the sections in run order.
Shared pieces: :mod:`.settings` (what is measured), :mod:`.configs` (the one place that
builds cimppo_jax configs), :mod:`.programs` (our compiled programs), :mod:`.timing`,
:mod:`.stats`, :mod:`.memory`, :mod:`.flops`, :mod:`.machine`.

Method (see docs/BENCHMARKS.md): each figure is the median of ``repeats`` timed calls
after one untimed warm-up call; compared programs run interleaved (A, B, A, B, ...) and a
ratio is the median of the pair-by-pair ratios. Compile time is ``lower + compile`` of the
timed program, peak memory is XLA's buffer assignment of it (``memory_analysis``).
"""
