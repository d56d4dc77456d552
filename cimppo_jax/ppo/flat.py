"""The actor's and the critic's parameters as two flat vectors, for the optimizer.

On a CPU, a minibatch step of PPO's small networks is dominated by small kernels, one or
more per parameter leaf for the gradient-norm clip and Adam (13 leaves at 64-64). Raveling
each group into one vector runs the clip and Adam as a few kernels over two vectors; the
arithmetic is the same, element by element (the clip's norms sum in another order, which
is float rounding). The networks keep their tree of parameters: only the gradients, Adam's
moments and the step are flat.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

GROUPS = ("actor", "critic")


def groups_of(labels) -> tuple[str, ...]:
    """The groups that have leaves in ``labels``, in :data:`GROUPS` order."""
    present = set(jax.tree.leaves(labels))
    return tuple(g for g in GROUPS if g in present)


def flatten_groups(tree, labels) -> dict:
    """``{group: vector}``: each group's leaves of ``tree``, raveled, in tree order."""
    leaves, tags = jax.tree.leaves(tree), jax.tree.leaves(labels)
    return {
        g: jnp.concatenate([x.ravel() for x, t in zip(leaves, tags, strict=True) if t == g])
        for g in groups_of(labels)
    }


def unflatten_groups(flat: dict, labels, like):
    """:func:`flatten_groups` undone: ``flat``'s vectors cut into the leaves of ``like``."""
    leaves, treedef = jax.tree.flatten(like)
    offsets = dict.fromkeys(flat, 0)
    out = []
    for x, g in zip(leaves, jax.tree.leaves(labels), strict=True):
        out.append(flat[g][offsets[g] : offsets[g] + x.size].reshape(x.shape))
        offsets[g] += x.size
    return jax.tree.unflatten(treedef, out)


def _same_structure(a, b) -> bool:
    return jax.tree.structure(a) == jax.tree.structure(b)


def flatten_state(opt_state, labels):
    """``opt_state`` with every parameter-shaped subtree (Adam's moments) flattened."""
    shaped = lambda x: _same_structure(x, labels)
    return jax.tree.map(
        lambda x: flatten_groups(x, labels) if shaped(x) else x, opt_state, is_leaf=shaped
    )


def unflatten_state(flat_state, labels, like):
    """:func:`flatten_state` undone: the moments back in the parameters' tree ``like``."""
    flat = jax.tree.structure(dict.fromkeys(groups_of(labels), 0))
    grouped = lambda x: jax.tree.structure(x) == flat
    return jax.tree.map(
        lambda x: unflatten_groups(x, labels, like) if grouped(x) else x,
        flat_state,
        is_leaf=grouped,
    )
