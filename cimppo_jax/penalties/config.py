"""Typed configuration of the policy penalty, validated before anything is traced.

Static fields (names, counts, switches) are ``pytree_node=False``; rates and sizes such as
``alpha``, ``sigma``, ``epsilon`` are pytree leaves, so a sweep can ``jax.vmap`` over a
:class:`PenaltyConfig` whose numeric fields are arrays.
"""

from __future__ import annotations

import dataclasses

from flax import struct

from cimppo_jax.divergences.cim import ESTIMATORS
from cimppo_jax.divergences.kernels import KERNELS, SIGMA_RULES
from cimppo_jax.penalties.registry import PENALTIES, get_penalty
from cimppo_jax.penalties.switch import is_switched, members_of
from cimppo_jax.validation import (
    check_bool,
    check_choice,
    check_index,
    check_number,
    check_positive_int,
)

__all__ = [
    "PENALTIES",
    "PenaltyConfig",
    "check_bool",
    "check_choice",
    "check_number",
    "check_positive_int",
]


@struct.dataclass
class PenaltyConfig:
    """Which PPO surrogate to use and its constants (Table III defaults).

    Attributes:
      penalty: a name from :data:`cimppo_jax.PENALTIES`: ``"clip"`` (eq. 25-26), ``"kl"``
        (eq. 24, Algorithm 1), ``"cim"`` (Section IV.B, Algorithm 2) or a registered one;
        or several joined by ``"+"`` (``"clip+kl+cim"``): one program for all of them, the
        one optimised chosen by ``member`` (:mod:`cimppo_jax.penalties.switch`).
      kernel: a name from :data:`cimppo_jax.KERNELS` (CIM only).
      sigma_rule: ``"fixed"`` (use ``sigma``), ``"component"`` (a per-component scale
        from the old policy's std, times ``sigma``, floored at ``sigma_floor``) or
        ``"silverman"`` (Silverman's pooled rule; docs/PAPER.md, section 5).
      estimator: ``"params"`` or ``"samples"`` (see :func:`cimppo_jax.policy_cim`).
      num_samples: K for the samples estimator.
      squared: penalise CIM^2 instead of CIM.
      beta_min, beta_max: bounds on KL-PPO's adaptive beta.
      alpha_min, alpha_max: bounds on the adaptive CIM's alpha (``cim_adaptive``).
      alpha: CIM penalty weight (Table III: 1); the weight of any fixed-weight penalty.
      sigma: fixed kernel size (Algorithm 2: 1), or the scale of the Silverman estimate.
      sigma_floor: lower bound of the estimated kernel size.
      epsilon: clip range (Table III: 0.2); also sets the clip-fraction diagnostic.
      d_targ: KL target (Table III: 0.1).
      init_beta: initial KL coefficient (Table III: 0.5); the adaptive CIM starts at the
        alpha of the same strength, ``2 d init_beta`` (``cim_adaptive``).
      cim_target: the adaptive CIM's target CIM^2 per update (``cim_adaptive``, Algorithm 1's
        rule on alpha: halve below cim_target / 1.5, double above 1.5 cim_target).
      member: which member of a ``"+"``-joined ``penalty`` this config optimises (its
        index, traced so that the members share a program; 0 otherwise). Set by code
        (:func:`cimppo_jax.penalties.switch.switched`), never a sweep flag or grid axis.
    """

    penalty: str = struct.field(pytree_node=False, default="cim")
    kernel: str = struct.field(pytree_node=False, default="gaussian")
    sigma_rule: str = struct.field(pytree_node=False, default="fixed")
    estimator: str = struct.field(pytree_node=False, default="params")
    num_samples: int = struct.field(pytree_node=False, default=8)
    squared: bool = struct.field(pytree_node=False, default=False)
    beta_min: float = struct.field(pytree_node=False, default=1e-4)
    beta_max: float = struct.field(pytree_node=False, default=10.0)
    alpha_min: float = struct.field(pytree_node=False, default=1e-3)
    alpha_max: float = struct.field(pytree_node=False, default=1e4)
    alpha: float = 1.0
    sigma: float = 1.0
    sigma_floor: float = 0.1
    epsilon: float = 0.2
    d_targ: float = 0.1
    init_beta: float = 0.5
    cim_target: float = 1e-3
    member: float = struct.field(default=0.0, metadata={"internal": True})

    def __post_init__(self):
        if is_switched(self.penalty):
            get_penalty(self.penalty)  # every member registered, or one line naming it
            check_index(f"member of {self.penalty!r}", self.member, len(members_of(self.penalty)))
        else:
            check_choice("penalty", self.penalty, tuple(PENALTIES))
        check_choice("kernel", self.kernel, tuple(KERNELS))
        check_choice("sigma_rule", self.sigma_rule, SIGMA_RULES)
        check_choice("estimator", self.estimator, ESTIMATORS)
        check_positive_int("num_samples", self.num_samples)
        check_bool("squared", self.squared)
        if not (0 < self.beta_min <= self.beta_max):
            raise ValueError(
                f"need 0 < beta_min <= beta_max, got beta_min={self.beta_min!r}, "
                f"beta_max={self.beta_max!r}"
            )
        if not (0 < self.alpha_min <= self.alpha_max):
            raise ValueError(
                f"need 0 < alpha_min <= alpha_max, got alpha_min={self.alpha_min!r}, "
                f"alpha_max={self.alpha_max!r}"
            )
        check_number("alpha", self.alpha, nonnegative=True)
        check_number("sigma", self.sigma, positive=True)
        check_number("sigma_floor", self.sigma_floor, positive=True)
        check_number("epsilon", self.epsilon, positive=True, below=1.0)
        check_number("d_targ", self.d_targ, positive=True)
        check_number("init_beta", self.init_beta, positive=True)
        check_number("cim_target", self.cim_target, positive=True)

    def vmap_axes(self, **axes) -> PenaltyConfig:
        """A ``PenaltyConfig``-shaped ``in_axes`` prefix for ``jax.vmap`` over this config.

        ``config.vmap_axes(alpha=0, sigma=0)`` maps the named numeric fields over axis 0 and
        leaves the others unbatched (``None``); the static fields are copied, since they are
        the pytree's aux data and must match. Built without ``__post_init__``, whose checks
        would reject an axis ``0`` for ``sigma`` or ``epsilon``.
        """
        fields = dataclasses.fields(self)
        numeric = [f.name for f in fields if f.metadata.get("pytree_node", True)]
        unknown = sorted(set(axes) - set(numeric))
        if unknown:
            raise ValueError(f"unknown numeric fields {unknown}; valid fields are {numeric}")
        spec = object.__new__(type(self))
        for f in fields:
            value = axes.get(f.name) if f.name in numeric else getattr(self, f.name)
            object.__setattr__(spec, f.name, value)
        return spec
