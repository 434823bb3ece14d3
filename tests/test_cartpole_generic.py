"""The generic N-pole cart (plants/cartpole.py ``step_generic`` through ``derivative``).

The 1- and 2-pole systems are stepped by their own kernels (``rk4_1``, ``rk4_2``, which ``cartpole.step`` picks);
the generic path must give the same bits for them, as the module says. Three poles have no kernel of their own:
they are checked against a plain-Python RK4 of the equations printed in the module docstring (Gomez et al. 2008,
thesis §2.1.2), written here from the docstring alone, with its constants typed in.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from plants import cartpole

STEPS = 150   # control steps (3 s) per trajectory


def _params(lengths: tuple[float, ...], masses: tuple[float, ...]) -> np.ndarray:
    return cartpole.make_params(lengths, masses, 36.0)


def _trajectories(n_poles: int, seed: int, count: int = 6) -> list[tuple[np.ndarray, list[float]]]:
    """(start state, forces) pairs: starts near upright with non-zero velocities, bang-bang and real forces."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        start = np.zeros(2 + 2 * n_poles)
        start[0] = rng.uniform(-1.0, 1.0)
        start[1] = rng.uniform(-0.5, 0.5)
        start[2::2] = rng.uniform(-0.1, 0.1, n_poles)
        start[3::2] = rng.uniform(-0.3, 0.3, n_poles)
        if k % 2:
            forces = rng.uniform(-10.0, 10.0, STEPS).tolist()
        else:
            forces = (10.0 * rng.choice([-1.0, 1.0], STEPS)).tolist()
        out.append((start, forces))
    return out


def _kernel(state: np.ndarray, params: np.ndarray, force: float) -> np.ndarray:
    """One control step through the dedicated kernel, called directly."""
    if state.shape[0] == 4:
        return np.array(cartpole.rk4_1(*state, force, cartpole.consts1(params)))
    return np.array(cartpole.rk4_2(*state, force, cartpole.consts2(params)))


@pytest.mark.parametrize("n_poles,lengths,masses", [(1, (1.0,), (0.1,)), (1, (0.5,), (0.1,)),
                                                    (2, (1.0, 0.1), (0.1, 0.01))])
def test_the_generic_path_gives_the_kernels_bits(n_poles, lengths, masses):
    params = _params(lengths, masses)
    for start, forces in _trajectories(n_poles, seed=17 + n_poles):
        via_step, generic, direct = start.copy(), start.copy(), start.copy()
        work_a, work_b = np.zeros((5, start.size)), np.zeros((5, start.size))
        for t, f in enumerate(forces):
            cartpole.step(via_step, params, f, work_a)
            cartpole.step_generic(generic, params, f, work_b)
            direct = _kernel(direct, params, f)
            assert via_step.tobytes() == direct.tobytes(), f"step is not the {n_poles}-pole kernel at step {t + 1}"
            assert generic.tobytes() == direct.tobytes(), \
                f"step {t + 1}: generic {generic.tolist()} != kernel {direct.tolist()}"
        # the trajectories moved: a kernel that left the state alone would also agree with itself
        assert not np.allclose(direct, start)


# ---- three poles against the docstring's equations ---------------------------------------------------------
G, CART, MU_C, MU_P, FORCE_DT, SUBSTEPS = -9.8, 1.0, 0.00005, 0.000002, 0.02, 2


def _derivative(s: list[float], force: float, poles: list[tuple[float, float]]) -> list[float]:
    """d(state)/dt of the docstring's equations; ``poles`` are (mass m_i, half-length l_i)."""
    xd = s[1]
    sgn = (xd > 0) - (xd < 0)
    f_tilde = m_tilde = 0.0
    for i, (m, l) in enumerate(poles):
        th, thd = s[2 + 2 * i], s[3 + 2 * i]
        f_tilde += m * l * thd ** 2 * math.sin(th) + 0.75 * m * math.cos(th) * (
            MU_P * thd / (m * l) + G * math.sin(th))
        m_tilde += m * (1 - 0.75 * math.cos(th) ** 2)
    h_acc = (force - MU_C * sgn + f_tilde) / (CART + m_tilde)
    out = [xd, h_acc]
    for i, (m, l) in enumerate(poles):
        th, thd = s[2 + 2 * i], s[3 + 2 * i]
        out += [thd, -3 / (4 * l) * (h_acc * math.cos(th) + G * math.sin(th) + MU_P * thd / (m * l))]
    return out


def _rk4_step(s: list[float], force: float, poles: list[tuple[float, float]]) -> list[float]:
    """One 0.02 s control step: two classical RK4 steps of 0.01 s."""
    h = FORCE_DT / SUBSTEPS
    for _ in range(SUBSTEPS):
        k1 = _derivative(s, force, poles)
        k2 = _derivative([a + h / 2 * b for a, b in zip(s, k1)], force, poles)
        k3 = _derivative([a + h / 2 * b for a, b in zip(s, k2)], force, poles)
        k4 = _derivative([a + h * b for a, b in zip(s, k3)], force, poles)
        s = [a + h / 6 * (p + 2 * q + 2 * r + w) for a, p, q, r, w in zip(s, k1, k2, k3, k4)]
    return s


def test_three_poles_follow_the_docstrings_equations():
    full_lengths, masses = (1.0, 0.5, 0.1), (0.1, 0.05, 0.01)
    params = _params(full_lengths, masses)
    poles = [(m, length / 2) for m, length in zip(masses, full_lengths)]
    for start, forces in _trajectories(3, seed=23):
        state, work = start.copy(), np.zeros((5, start.size))
        twin = start.tolist()
        for t, f in enumerate(forces):
            cartpole.step(state, params, f, work)
            twin = _rk4_step(twin, f, poles)
            # the two sum in different orders: the last bits differ, and differences grow with the motion
            np.testing.assert_allclose(state, twin, rtol=1e-9, atol=1e-12, err_msg=f"step {t + 1}")
        assert max(abs(v) for v in twin[2::2]) > 0.05   # the poles swung: the equations were exercised
