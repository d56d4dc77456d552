"""Several penalties behind one compiled program: the member a traced index.

``PenaltyConfig(penalty="clip+kl+cim", member=1)`` optimises KL-PPO's surrogate (eq. 24,
Algorithm 1), with ``member=0`` Clip-PPO's (eq. 25-26) and with ``member=2`` CIM's
(Algorithm 2). The name is static and ``member`` is a traced number, so runs of the three
penalties that agree on every static setting trace, lower and compile one program between
them (a run's programs are cached by the config's static fields): the sweep's main job
compiles once what it compiled three times. Each entry of the table (objective, adaptation,
initial coefficient, diagnostics) is ``jax.lax.switch`` over the members' own, so a row
computes exactly its member's surrogate: with an unbatched ``member`` XLA runs one branch,
and under a ``vmap`` over ``member`` every branch runs and each row selects its own.

What a member shares with the others is what the config holds once: its static fields
(kernel, ``squared``, ``sigma_rule``, ...). A member reads only its own ``Penalty.fields``,
so the static fields it ignores change nothing in its training, only the ``cim``
diagnostic that every penalty logs (which then means the same in every row).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from cimppo_jax.penalties.registry import Penalty

#: Joins the members' names into a switched penalty's name (``"clip+kl+cim"``).
SEPARATOR = "+"


def is_switched(name) -> bool:
    """Whether ``name`` names a switched penalty (members joined by :data:`SEPARATOR`)."""
    return isinstance(name, str) and SEPARATOR in name


def switched_name(members) -> str:
    """The switched penalty of ``members`` (registered names, at least two, each once)."""
    members = list(members)
    if len(members) < 2 or len(set(members)) != len(members):
        raise ValueError(f"a switched penalty needs two or more distinct members, got {members}")
    return SEPARATOR.join(members)


def members_of(name: str) -> tuple[str, ...]:
    """The member names of a switched penalty, in index order."""
    return tuple(name.split(SEPARATOR))


def member_name(config) -> str:
    """The penalty a config optimises: its name, or its member's (host side: ``member``
    must be a concrete number)."""
    if not is_switched(config.penalty):
        return config.penalty
    return members_of(config.penalty)[int(round(float(config.member)))]


def _index(config, n: int):
    return jnp.clip(jnp.round(jnp.asarray(config.member)).astype(jnp.int32), 0, n - 1)


def _identity_adapt(config, coef, value):
    del config, value
    return jnp.asarray(coef, jnp.float32)


@functools.cache
def switch_penalty(name: str, specs: tuple[Penalty, ...]) -> Penalty:
    """The :class:`Penalty` of a switched ``name`` whose members' entries are ``specs``
    (cached per entries, so a re-registered member gives a new one); ``ValueError`` for
    members whose adaptations log different metrics (one column cannot hold both)."""
    switched_name(members_of(name))  # two or more, distinct
    members = members_of(name)
    n = len(specs)
    adaptive = [s for s in specs if s.adapt is not None]
    metrics = sorted({s.adapt_metric for s in adaptive})
    if len(metrics) > 1:
        raise ValueError(
            f"penalty {name!r}: its members adapt on different statistics {metrics}; "
            "run them as separate programs"
        )

    # The branches close over their inputs: PolicyTerms is no pytree, and closed-over
    # tracers are operands of the switch all the same.
    def objective(config, terms):
        branches = [functools.partial(s.objective, config, terms) for s in specs]
        return jax.lax.switch(_index(config, n), branches)

    def initial(config, action_size):
        starts = [jnp.asarray(s.initial_coef(config, action_size), jnp.float32) for s in specs]
        return jnp.stack(starts)[_index(config, n)]

    adapt = statistic = None
    if adaptive:
        # A member without an adaptation keeps its coefficient and logs the statistic of
        # the first adaptive member (a real quantity between the two policies).
        fallback = adaptive[0].adapt_statistic

        def adapt(config, coef, value):
            rules = [s.adapt or _identity_adapt for s in specs]
            coef = jnp.asarray(coef, jnp.float32)
            branches = [functools.partial(r, config, coef, value) for r in rules]
            return jax.lax.switch(_index(config, n), branches)

        def statistic(config, mean_old, std_old, mean_new, std_new):
            stats = [s.adapt_statistic or fallback for s in specs]
            args = (config, mean_old, std_old, mean_new, std_new)
            return jax.lax.switch(_index(config, n), [functools.partial(f, *args) for f in stats])

    diagnostics = None
    if any(s.diagnostics is not None for s in specs):

        def diagnostics(config, terms):
            # Every branch returns every member's keys (NaN where a member has none); the
            # calls here only name the keys, and jit drops their unused values.
            named = [s.diagnostics(config, terms) for s in specs if s.diagnostics is not None]
            keys = list(dict.fromkeys(k for d in named for k in d))

            def branch(s):
                def fn():
                    own = {} if s.diagnostics is None else s.diagnostics(config, terms)
                    return {k: jnp.asarray(own.get(k, jnp.nan), jnp.float32) for k in keys}

                return fn

            return jax.lax.switch(_index(config, n), [branch(s) for s in specs])

    fields = tuple(dict.fromkeys(f for s in specs for f in (*s.fields, "member")))
    return Penalty(
        name=name.replace(SEPARATOR, "_"),
        objective=objective,
        fields=fields,
        summary="one of " + ", ".join(members) + ", chosen by the traced index `member`",
        adapt=adapt,
        adapt_statistic=statistic,
        adapt_metric=metrics[0] if metrics else "",
        diagnostics=diagnostics,
        init=initial,
    )
