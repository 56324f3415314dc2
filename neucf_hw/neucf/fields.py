"""Dynamic neural field elements (COSIVINA-style: each element has reset() and step()).

Discrete Amari field, explicit Euler with a unit step (tau in steps), as in the reference:

    f(u)   = 1 / (1 + exp(-beta u))                       (computed before the update)
    u     <- u + (-u + h + s + W f(u)) / tau + q G (n)     (n ~ N(0, I), new draw every step)
    W(d)   = c_exc Gn(d; s_exc) - c_inh Gn(d; s_inh) - g_inh,   d = -half .. half

Gn is a Gaussian normalised to sum 1 over d, the convolution is circular (the field is a ring).
Both W and the noise filter G are precomputed circulant matrices, so a step is two mat-vecs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

FIELD_SIZE = 181


def gauss_norm(size: int, sigma: float) -> Array:
    """Gaussian over offsets d = -(size//2) .. size//2, normalised to sum 1 (zero kernel for sigma<=0)."""
    half = size // 2
    d = np.arange(-half, size - half, dtype=float)
    if sigma <= 0:
        return np.zeros(size)
    g = np.exp(-0.5 * (d / sigma) ** 2)
    return g / g.sum()


def circulant(kernel: Array) -> Array:
    """Matrix M with (M v)_i = sum_k kernel[(i - k) wrapped into -half..half] v_k."""
    size = kernel.size
    half = size // 2
    i = np.arange(size)
    d = (i[:, None] - i[None, :] + half) % size  # index into kernel for offset i-k
    return kernel[d]


def sigmoid(u: Array, beta: float) -> Array:
    return 0.5 * (1.0 + np.tanh(0.5 * beta * u))


def gaussian_bumps(size: int, centres: Array, amplitudes: Array, sigma: float) -> Array:
    """Sum of unnormalised Gaussians (peak = amplitude) at fractional neuron positions."""
    if len(centres) == 0:
        return np.zeros(size)
    i = np.arange(size, dtype=float)
    g = np.exp(-0.5 * ((i[None, :] - np.asarray(centres)[:, None]) / sigma) ** 2)
    return np.asarray(amplitudes) @ g


@dataclass(frozen=True)
class FieldParams:
    """One field's parameters; defaults are the reference's initDNFParams with tau = 5."""

    tau: float = 5.0  # steps
    h: float = -5.0
    beta: float = 1.0
    c_exc: float = 0.0
    sigma_exc: float = 5.0
    c_inh: float = 0.0
    sigma_inh: float = 40.0
    g_inh: float = 0.8
    noise: float = 0.25
    sigma_noise: float = 5.0
    u0: float | None = None  # initial activation; None = resting level h
    size: int = FIELD_SIZE

    def validate(self, name: str = "field") -> None:
        if self.tau < 1.0:
            raise ValueError(f"{name}.tau must be >= 1 step, got {self.tau}")
        if self.size < 3 or self.size % 2 == 0:
            raise ValueError(f"{name}.size must be odd and >= 3, got {self.size}")
        if self.noise < 0 or self.beta <= 0:
            raise ValueError(f"{name}: noise must be >= 0 and beta > 0")

    def kernel(self) -> Array:
        return (
            self.c_exc * gauss_norm(self.size, self.sigma_exc)
            - self.c_inh * gauss_norm(self.size, self.sigma_inh)
            - self.g_inh
        )


class DynamicField:
    """One 1-D dynamic neural field on a ring of `size` neurons."""

    def __init__(self, name: str, params: FieldParams, rng: np.random.Generator) -> None:
        params.validate(name)
        self.name = name
        self.params = params
        self.rng = rng
        # a kernel without local terms is pure global inhibition: W f = -g_inh sum(f), O(n)
        self._global_only = params.c_exc == 0 and params.c_inh == 0
        self.W = circulant(params.kernel())
        self.G = circulant(params.noise * gauss_norm(params.size, params.sigma_noise))
        self.u = np.zeros(params.size)
        self.reset()

    def reset(self) -> None:
        p = self.params
        self.u = np.full(p.size, p.h if p.u0 is None else p.u0, dtype=float)
        self._f = sigmoid(self.u, p.beta)

    @property
    def output(self) -> Array:
        """f(u) of the current activation (read-only view; copy before keeping it)."""
        return self._f

    def step(self, stimulus: Array) -> None:
        p = self.params
        f = self._f
        interaction = -p.g_inh * f.sum() if self._global_only else self.W @ f
        du = (-self.u + p.h + stimulus + interaction) / p.tau
        noise = self.G @ self.rng.standard_normal(p.size) if p.noise > 0 else 0.0
        self.u = self.u + du + noise
        self._f = sigmoid(self.u, p.beta)
