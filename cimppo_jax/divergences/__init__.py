"""Divergences between two diagonal Gaussian policies: Table I's kernels, correntropy and the
CIM (eq. 36), and the KL. Pure math: these modules import jax and chex only."""
