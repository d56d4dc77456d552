"""``cimppo_jax.runs.configio``: configs to JSON and back, field introspection."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from flax import struct

from cimppo_jax.brax.trainer import TrainConfig
from cimppo_jax.gym.trainer import GymTrainConfig
from cimppo_jax.penalties.config import PenaltyConfig
from cimppo_jax.ppo.config import Hyperparams, PPOConfig
from cimppo_jax.ppo.networks import NetworkConfig
from cimppo_jax.runs.configio import (
    config_from_dict,
    config_to_dict,
    dict_diff,
    field_docs,
    traced_fields,
)


def _json_round_trip(config):
    text = json.dumps(config_to_dict(config), allow_nan=False)
    return config_from_dict(type(config), json.loads(text))


def test_train_config_round_trips_through_json():
    config = TrainConfig(
        env="inverted_pendulum",
        num_envs=8,
        unroll_length=4,
        total_steps=64,
        num_eval_episodes=3,
        ppo=PPOConfig(
            num_minibatches=2,
            max_grad_norm=None,
            network=NetworkConfig(actor_widths=(8, 4), shared_torso=True),
        ),
        hparams=Hyperparams(gamma=0.9, penalty=PenaltyConfig(penalty="kl", squared=True)),
    )
    back = _json_round_trip(config)
    assert back == config
    assert back.ppo.network.actor_widths == (8, 4) and back.ppo.max_grad_norm is None
    assert isinstance(back.hparams.penalty, PenaltyConfig) and back.hparams.penalty.squared


def test_gym_train_config_round_trips_through_json():
    config = GymTrainConfig(
        env="Pendulum-v1",
        num_envs=2,
        unroll_length=16,
        total_steps=64,
        max_episode_steps=50,
        ppo=PPOConfig(
            num_minibatches=4,
            normalize_reward=True,
            anneal_lr=True,
            network=NetworkConfig(activation="relu"),
        ),
        hparams=Hyperparams(actor_lr=1e-3, penalty=PenaltyConfig(kernel="biweight", alpha=0.5)),
    )
    d = config_to_dict(config)
    assert d["max_episode_steps"] == 50 and d["ppo"]["normalize_reward"] is True
    assert d["hparams"]["penalty"]["alpha"] == 0.5
    assert d["ppo"]["network"]["actor_widths"] == [64, 64]
    assert _json_round_trip(config) == config


def test_scalars_are_plain_and_arrays_are_refused():
    hp = Hyperparams(gamma=np.float32(0.5), penalty=PenaltyConfig(alpha=np.asarray(2.0)))
    d = config_to_dict(hp)
    assert type(d["gamma"]) is float and d["penalty"]["alpha"] == 2.0
    stacked = PenaltyConfig(alpha=np.ones(3))
    with pytest.raises(ValueError, match=r"PenaltyConfig.alpha holds an array of shape \(3,\)"):
        config_to_dict(stacked)
    with pytest.raises(ValueError, match="needs a dataclass instance"):
        config_to_dict({"gamma": 0.9})


def test_missing_fields_take_defaults_and_unknown_ones_are_named():
    assert config_from_dict(Hyperparams, {"gamma": 0.5}) == Hyperparams(gamma=0.5)
    with pytest.raises(ValueError, match=r"unknown fields \['gama'\] in Hyperparams; valid"):
        config_from_dict(Hyperparams, {"gama": 0.5})
    with pytest.raises(ValueError, match=r"unknown fields \['x'\] in TrainConfig.hparams.penalty"):
        config_from_dict(TrainConfig, {"hparams": {"penalty": {"x": 1}}})
    with pytest.raises(ValueError, match="invalid kernel 'nope'"):  # the class still validates
        config_from_dict(PenaltyConfig, {"kernel": "nope"})


@struct.dataclass
class _Inner:
    size: int = struct.field(pytree_node=False, default=3)
    widths: tuple = struct.field(pytree_node=False, default=((1, 2), (3,)))
    rate: float = 0.1


@dataclasses.dataclass(frozen=True)
class _Outer:
    """A made-up config.

    Attributes:
      inner: a nested config
        found by its factory.
      other, third: two fields
        with one text.
    """

    inner: _Inner = dataclasses.field(default_factory=lambda: _Inner(size=4))
    other: _Inner = _Inner()
    third: str | None = None


def test_nested_classes_are_found_by_default_or_factory():
    config = _Outer(inner=_Inner(size=5, widths=((7,),), rate=0.3), third="x")
    d = json.loads(json.dumps(config_to_dict(config)))
    assert d["inner"]["widths"] == [[7]]
    back = config_from_dict(_Outer, d)
    assert back == config and back.inner.widths == ((7,),)
    assert config_from_dict(_Outer, {}) == _Outer()


def test_traced_fields_and_their_docs():
    assert traced_fields(_Inner) == ["rate"]
    assert "penalty" not in traced_fields(Hyperparams)  # a nested config, not a number
    assert {"actor_lr", "gamma", "ent_coef"} <= set(traced_fields(Hyperparams))
    assert {"alpha", "sigma", "epsilon"} <= set(traced_fields(PenaltyConfig))
    assert "kernel" not in traced_fields(PenaltyConfig)  # static
    docs = field_docs(_Outer)
    assert docs["inner"] == "a nested config found by its factory."
    assert docs["other"] == docs["third"] == "two fields with one text."
    assert field_docs(Hyperparams)["gamma"].startswith("discount")


def test_dict_diff_names_the_dotted_paths():
    a = {"x": 1, "n": {"y": 2, "z": [1]}}
    b = {"x": 1, "n": {"y": 3, "z": [1]}, "w": None}
    assert dict_diff(a, b) == [("n.y", 2, 3)]
    assert dict_diff(a, {**a, "w": 0}) == [("w", None, 0)]
