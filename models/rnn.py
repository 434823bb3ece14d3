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
    """Flat controller state: [previous outputs[n], next outputs[n], weights by input column[n_in + n + 1, n]]."""
    n_in, n = dims[0], dims[1]
    return 2 * n + (n_in + n + 1) * n


@njit(cache=True)
def reset(genome: np.ndarray, dims: np.ndarray, work: np.ndarray) -> None:
    _reset(genome, 0, dims, work, 0)


@njit(cache=True)
def step(genome: np.ndarray, dims: np.ndarray, work: np.ndarray, obs: np.ndarray, outputs: np.ndarray) -> None:
    """One synchronous update of every neuron; writes ``outputs`` (float64[n_out]). Needs :func:`reset` first."""
    _step(genome, 0, dims, work, 0, obs, 0, outputs, 0)


_U = np.uint64


# The compiled controller: reset() copies the weights into ``work`` column by column (all neurons' weights of
# input u_j side by side), so that step() accumulates every neuron's sum at once with contiguous, vectorisable
# loops. Each neuron's sum still starts at its bias and adds w_kj u_j for j in the genome's order, so the
# results are the same bits as the neuron-by-neuron loop. The underscored functions take offsets into flat
# arrays (a batch's rollouts share buffers; an array view would cost atomic reference counts).
@njit(cache=True, error_model="numpy", _nrt=False)
def _reset(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int) -> None:
    n_in, n = dims[0], dims[1]
    w = n_in + n + 1
    for k in range(w0, w0 + 2 * n):
        work[k] = 0.0
    t0 = w0 + 2 * n
    for k in range(n):
        for c in range(w):
            work[t0 + c * n + k] = genome[g0 + k * w + c]


@njit(cache=True, error_model="numpy", _nrt=False)
def _step(genome: np.ndarray, g0: int, dims: np.ndarray, work: np.ndarray, w0: int, obs: np.ndarray, o0: int,
          outputs: np.ndarray, u0: int) -> None:
    """:func:`step` on ``work[w0:]`` and ``obs[o0:]``, writing ``outputs[u0:]`` (the weights are in ``work``).
    Views are free without reference counting (_nrt=False); unsigned indices need no negative-index wraparound."""
    n_in, n, n_out, mode = dims[0], dims[1], dims[2], dims[3]
    st = work[w0:]
    x = obs[o0:]
    un = _U(n)
    s0 = un                               # the sums, then the new outputs
    col = un + un                         # weights of the current input column
    for k in range(un):
        st[s0 + k] = st[col + _U(n_in + n) * un + k]     # bias
    for i in range(n_in):
        xi = x[i]
        for k in range(un):
            st[s0 + k] += st[col + k] * xi
        col += un
    for j in range(un):
        yj = st[j]
        for k in range(un):
            st[s0 + k] += st[col + k] * yj
        col += un
    for k in range(un):
        st[s0 + k] = math.tanh(st[s0 + k])
    for k in range(un):
        st[k] = st[s0 + k]
    for k in range(n_out):
        if mode == 0:
            outputs[u0 + k] = 1.0 if st[k] > 0.0 else 0.0
        else:
            outputs[u0 + k] = (st[k] + 1.0) / 2.0
