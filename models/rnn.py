"""Recurrent neural network baseline (thesis §4.6).

n fully recurrent tanh neurons (5 in the thesis); neuron 0 is the output. Each neuron k has
w = n_inputs + n + 1 weights over the full input vector [inputs, previous neuron outputs (0 at the
first step), 1 (bias)]: y_k(t) = tanh(sum_j w_kj u_j(t)). Boolean output: y_0 > 0.

Weights start uniform in [-1, 1]; a mutated weight gets +U(-0.5, 0.5) (rate 0.1); crossover picks each
weight from either parent (§4.6; the original code swapped whole neurons).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from models.genome import GenomeLayout, LayoutBuilder


@dataclass(frozen=True)
class RNNConfig:
    n_inputs: int
    n_outputs: int = 1
    n_neurons: int = 5
    weight_init: float = 1.0
    weight_delta: float = 0.5
    output_mode: int = 0  # 0 boolean (y > 0), 1 real ((y + 1) / 2)

    def dims(self) -> np.ndarray:
        return np.array([self.n_inputs, self.n_neurons, self.n_outputs, self.output_mode], dtype=np.int64)

    def layout(self) -> GenomeLayout:
        if self.n_outputs > self.n_neurons:
            raise ValueError("an RNN needs at least as many neurons as outputs")
        b = LayoutBuilder()
        w = self.n_inputs + self.n_neurons + 1
        for k in range(self.n_neurons):
            b.vector(f"n{k}.w", w, -self.weight_init, self.weight_init, self.weight_delta)
        return b.build()


@njit(cache=True)
def work_size(genome: np.ndarray, dims: np.ndarray) -> int:
    """Flat controller state: [previous outputs[n], next outputs[n]]."""
    return 2 * dims[1]


@njit(cache=True)
def reset(genome: np.ndarray, dims: np.ndarray, work: np.ndarray) -> None:
    _reset(genome, 0, dims, work, 0)


@njit(cache=True)
def step(genome: np.ndarray, dims: np.ndarray, work: np.ndarray, obs: np.ndarray, outputs: np.ndarray) -> None:
    """One synchronous update of every neuron; writes ``outputs`` (float64[n_out])."""
    _step(genome, 0, dims, work, 0, obs, 0, outputs, 0)


@njit(cache=True)
def _reset(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int) -> None:
    for k in range(w0, w0 + 2 * dims[1]):
        work[k] = 0.0


@njit(cache=True)
def _step(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int, obs: np.ndarray, o0: int,
          outputs: np.ndarray, u0: int) -> None:
    """:func:`step` on ``genome[g0:]``, ``work[w0:]``, ``obs[o0:]``, writing ``outputs[u0:]``."""
    n_in, n, n_out, mode = dims[0], dims[1], dims[2], dims[3]
    w = n_in + n + 1
    for k in range(n):
        base = g0 + k * w
        s = genome[base + n_in + n]
        for i in range(n_in):
            s += genome[base + i] * obs[o0 + i]
        for j in range(n):
            s += genome[base + n_in + j] * work[w0 + j]
        work[w0 + n + k] = math.tanh(s)
    for k in range(n):
        work[w0 + k] = work[w0 + n + k]
    for k in range(n_out):
        if mode == 0:
            outputs[u0 + k] = 1.0 if work[w0 + k] > 0.0 else 0.0
        else:
            outputs[u0 + k] = (work[w0 + k] + 1.0) / 2.0
