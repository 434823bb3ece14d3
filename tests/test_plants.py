"""The compiled plants (plants/*.py) against the plain-Python reference (tests/reference.py) and physics.

Golden trajectories: a fixed, deterministic action sequence replayed through the compiled step functions and
through the reference gives the same states to 1e-9 relative. Physics checks that do not rely on either
implementation: energy conservation of the frictionless cart-pole (and the work of a constant force),
dissipation by friction, the small-angle pendulum period, the acrobot's energy, the mountain car's walls and
velocity bound, the failure limits, and non-finite states through ``workers.evaluate.evaluate``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import reference as ref

from models.registry import build_model
from plants import acrobot, cartpole, kinds, mountain_car
from plants.registry import build_task
from protocol.spec import parse_spec
from workers.evaluate import evaluate, trace

RTOL = 1e-9
ATOL = 1e-14
STEPS = 200


def spec_of(plant: dict, model: dict | None = None):
    return parse_spec({"plant": plant, "model": model or {"name": "rnn"}})


def task_of(plant: dict):
    return build_task(spec_of(plant).plant)


def bang_pattern(t: int) -> float:
    """A fixed, aperiodic-looking +-1 sequence."""
    return 1.0 if (t * 7) % 11 < 5 else -1.0


def three_way(t: int) -> float:
    """A fixed sequence over {0, -1, +1}, switching every 10 steps (roughly the acrobot's swing period)."""
    return (1.0, -1.0, 0.0, 1.0, -1.0)[(t // 10) % 5]


def assert_close_rows(compiled: list, expected: list, what: str) -> None:
    a = np.array(compiled, dtype=np.float64)
    b = np.array(expected, dtype=np.float64)
    assert a.shape == b.shape, what
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL, err_msg=what)


# ---- codes and constants ------------------------------------------------------------------------------------
def test_reference_codes_match_plants_kinds():
    for name in ("PLANT_CARTPOLE", "PLANT_ACROBOT", "PLANT_MOUNTAIN_CAR", "PLANT_PATTERN", "ACTION_BANG_BANG",
                 "ACTION_REAL", "ACTION_ARGMAX3", "ACTION_PATTERN", "STATUS_TIMEOUT", "STATUS_FAILED",
                 "STATUS_GOAL", "STATUS_NAN"):
        assert getattr(ref, name) == getattr(kinds, name), name


@pytest.mark.parametrize("plant, lengths, masses, limit", [
    ({"name": "single-pole", "pole_length": 0.5}, (0.5,), (0.1,), 12.0),
    ({"name": "single-pole"}, (1.0,), (0.1,), 12.0),
    ({"name": "single-pole", "pole_length": 2.0}, (2.0,), (0.1,), 12.0),
    ({"name": "double-pole"}, (1.0, 0.1), (0.1, 0.01), 36.0),
])
def test_cartpole_params_are_the_table_2_2_constants(plant, lengths, masses, limit):
    p = task_of(plant).params
    assert p[cartpole.P_NPOLES] == len(lengths)
    assert p[cartpole.P_FORCE] == 10.0
    assert p[cartpole.P_CART_MASS] == 1.0
    assert p[cartpole.P_MU_C] == 0.00005
    assert p[cartpole.P_G] == -9.8
    assert p[cartpole.P_DT] == pytest.approx(0.01, abs=1e-15)
    assert p[cartpole.P_SUBSTEPS] == 2
    assert p[cartpole.P_TRACK] == 2.4
    assert p[cartpole.P_ANGLE] == pytest.approx(math.radians(limit), rel=1e-15)
    for i, (length, m) in enumerate(zip(lengths, masses)):
        base = cartpole.P_POLES + cartpole.POLE_FIELDS * i
        assert (p[base], p[base + 1], p[base + 2]) == (m, length / 2.0, 0.000002)


@pytest.mark.parametrize("plant", [
    {"name": "single-pole"}, {"name": "single-pole", "velocities": False},
    {"name": "single-pole", "input_range": "unit", "pole_length": 2.0},
    {"name": "double-pole"}, {"name": "double-pole", "velocities": False, "input_range": "unit"},
    {"name": "acrobot"}, {"name": "mountain-car"}, {"name": "pattern", "pattern": 2},
])
def test_observation_rows_match_tables_4_1_to_4_4_and_plant_sections(plant):
    """plants.registry's obs_spec against the scalings derived independently in tests/reference.py."""
    spec = spec_of(plant).plant
    task = build_task(spec)
    rt = ref.task_from_spec(spec)
    expected = np.array(rt.obs_rows, dtype=np.float64).reshape(-1, 4)
    assert task.obs_spec.shape == expected.shape
    np.testing.assert_allclose(task.obs_spec, expected, rtol=1e-14, atol=0)
    assert task.action_mode == rt.action_mode
    assert task.max_steps == rt.max_steps
    assert task.n_outputs == rt.n_outputs
    np.testing.assert_array_equal(task.fixed_start, rt.start)


# ---- golden trajectories ------------------------------------------------------------------------------------
@pytest.mark.parametrize("length", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("forces", ["bang", "real"])
def test_single_pole_golden_trajectory(length, forces):
    task = task_of({"name": "single-pole", "pole_length": length})
    plant = ref.single_pole(length)
    s = np.array([0.1, -0.2, 0.03, -0.1])
    r = list(s)
    work = np.zeros((5, 4))
    got, want = [], []
    for t in range(STEPS):
        f = 10.0 * bang_pattern(t) if forces == "bang" else 10.0 * math.sin(0.37 * t)
        cartpole.step(s, task.params, f, work)
        r = plant.step(r, f)
        got.append(s.copy())
        want.append(r)
    assert_close_rows(got, want, f"single pole {length} m")
    assert np.abs(np.array(got)[:, 2]).max() > 1.0   # the pole really swung: not a trivial trajectory


@pytest.mark.parametrize("forces", ["bang", "real"])
def test_double_pole_golden_trajectory(forces):
    task = task_of({"name": "double-pole"})
    plant = ref.double_pole()
    s = task.fixed_start.copy()
    r = list(s)
    work = np.zeros((5, 6))
    got, want = [], []
    for t in range(STEPS):
        f = 10.0 * bang_pattern(t) if forces == "bang" else 10.0 * math.sin(0.37 * t)
        cartpole.step(s, task.params, f, work)
        r = plant.step(r, f)
        got.append(s.copy())
        want.append(r)
    assert_close_rows(got, want, "double pole")


@pytest.mark.parametrize("start", [[0.0, 0.0, 0.0, 0.0], [0.3, -0.2, 15.0, -35.0]])
def test_acrobot_golden_trajectory(start):
    """Second start: velocities beyond 4 pi and 9 pi, so both bounds act in the derivative and the step."""
    task = task_of({"name": "acrobot"})
    plant = ref.Acrobot()
    s = np.array(start, dtype=np.float64)
    r = list(s)
    work = np.zeros((5, 4))
    got, want = [], []
    for t in range(STEPS):
        a = three_way(t)
        acrobot.step(s, task.params, a, work)
        r = plant.step(r, a)
        got.append(s.copy())
        want.append(r)
    assert_close_rows(got, want, f"acrobot from {start}")
    assert np.abs(np.array(got)[:, 0]).max() > 0.3   # it swung


@pytest.mark.parametrize("start", [[-0.5, 0.0], [-1.1, -0.05], [0.3, 0.05], [-0.9, 0.07]])
def test_mountain_car_golden_trajectory(start):
    plant = ref.MountainCar()
    s = np.array(start, dtype=np.float64)
    r = list(s)
    got, want = [], []
    for t in range(STEPS):
        a = three_way(t)
        mountain_car.step(s, a)
        r = plant.step(r, a)
        got.append(s.copy())
        want.append(r)
    assert_close_rows(got, want, f"mountain car from {start}")


# ---- cart-pole physics --------------------------------------------------------------------------------------
# Energy of the Gomez model. Each pole is a uniform rod of mass m and half-length l (inertia m l^2 / 3 about
# its centre; the 3/4 and 4 l / 3 factors of §2.1.2 are those of such a rod). Its centre is at
# (x + l sin theta, l cos theta), so with G = -g = 9.8 m/s^2
#   T = 1/2 (M + sum m) x'^2 + sum [m l x' theta' cos theta + 2/3 m l^2 theta'^2],   V = sum m G l cos theta.
# The Euler-Lagrange equations of L = T - V give theta'' = 3/(4l) (G sin theta - x'' cos theta) and
# x'' (M + sum m (1 - 3/4 cos^2 theta)) = F + sum [m l theta'^2 sin theta - 3/4 m G sin theta cos theta],
# i.e. exactly the §2.1.2 equations without friction; hence dE/dt = F x' when mu_c = mu_p = 0.
def frictionless(params: np.ndarray) -> np.ndarray:
    q = params.copy()
    q[cartpole.P_MU_C] = 0.0
    q[cartpole.P_POLES + 2::cartpole.POLE_FIELDS] = 0.0
    return q


POLE_CASES = [
    ({"name": "single-pole"}, ref.single_pole(1.0), [0.0, 0.3, 0.2, -0.5]),
    ({"name": "single-pole", "pole_length": 0.5}, ref.single_pole(0.5), [0.0, -0.1, -0.1, 0.4]),
    ({"name": "double-pole"}, ref.double_pole(), [0.0, 0.3, 0.1, -0.2, -0.05, 0.4]),
]


@pytest.mark.parametrize("plant, model, start", POLE_CASES)
def test_frictionless_cartpole_conserves_energy(plant, model, start):
    params = frictionless(task_of(plant).params)
    s = np.array(start, dtype=np.float64)
    work = np.zeros((5, s.shape[0]))
    e0 = model.energy(list(s))
    drift = 0.0
    for _ in range(100):                      # 2 s: the poles fall through the horizontal and swing round
        cartpole.step(s, params, 0.0, work)
        drift = max(drift, abs(model.energy(list(s)) - e0))
    assert abs(s[2]) > math.pi / 2            # a large motion, not a small oscillation
    assert drift < 1e-6                       # J; the potential-energy scale m G l is ~0.5 J


@pytest.mark.parametrize("plant, model, start", POLE_CASES)
def test_frictionless_cartpole_energy_grows_by_the_work_of_the_force(plant, model, start):
    """dE/dt = F x': after n steps of constant F, E - E0 = F (x - x0)."""
    params = frictionless(task_of(plant).params)
    s = np.array(start, dtype=np.float64)
    work = np.zeros((5, s.shape[0]))
    e0, x0 = model.energy(list(s)), s[0]
    for _ in range(50):
        cartpole.step(s, params, 10.0, work)
    gained = model.energy(list(s)) - e0
    assert abs(gained) > 1.0
    assert gained == pytest.approx(10.0 * (s[0] - x0), rel=1e-7)   # RK4 error only


@pytest.mark.parametrize("which", ["cart", "hinge"])
@pytest.mark.parametrize("plant, model, start", POLE_CASES)
def test_friction_only_dissipates(plant, model, start, which):
    """With friction and no force the energy never increases (checks the signs of the friction terms). The
    Coulomb cart friction -mu_c sgn(x') is discontinuous at x' = 0, where an RK4 step straddling the switch can
    gain ~1e-6 J; a wrong sign would gain mu_c |x'| dt ~ 3e-3 J per step."""
    params = frictionless(task_of(plant).params)
    if which == "cart":
        params[cartpole.P_MU_C] = 0.5
    else:
        params[cartpole.P_POLES + 2::cartpole.POLE_FIELDS] = 0.0002   # small enough for RK4 stability at 0.01 s
    s = np.array(start, dtype=np.float64)
    work = np.zeros((5, s.shape[0]))
    energies = [model.energy(list(s))]
    for _ in range(100):
        cartpole.step(s, params, 0.0, work)
        energies.append(model.energy(list(s)))
    de = np.diff(energies)
    assert de.max() < (1e-5 if which == "cart" else 1e-9)
    assert energies[0] - energies[-1] > 1e-3


@pytest.mark.parametrize("length", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("cart_mass", [1e6, 1.0])
def test_small_angle_pendulum_period(length, cart_mass):
    """Gravity flipped (g = +9.8) hangs the pole below the cart: a pendulum. Linearising §2.1.2 gives
    omega^2 = 3 G / (4 l) (M + m) / (M + m / 4); for an immovable cart (M -> inf) T = 2 pi sqrt(4 l / (3 G))."""
    params = frictionless(task_of({"name": "single-pole", "pole_length": length}).params)
    params[cartpole.P_G] = 9.8
    params[cartpole.P_CART_MASS] = cart_mass
    s = np.array([0.0, 0.0, 0.01, 0.0])
    work = np.zeros((5, 4))
    theta = [s[2]]
    for _ in range(600):
        cartpole.step(s, params, 0.0, work)
        theta.append(s[2])
    crossings = [(i + theta[i] / (theta[i] - theta[i + 1])) * 0.02
                 for i in range(len(theta) - 1) if theta[i] > 0.0 >= theta[i + 1]]
    assert len(crossings) >= 4
    period = float(np.mean(np.diff(crossings)))
    l, m, g = length / 2.0, 0.1, 9.8
    predicted = 2.0 * math.pi * math.sqrt(4.0 * l / (3.0 * g) * (cart_mass + m / 4.0) / (cart_mass + m))
    assert period == pytest.approx(predicted, rel=1e-4)
    if cart_mass > 1e3:
        assert period == pytest.approx(2.0 * math.pi * math.sqrt(4.0 * l / (3.0 * g)), rel=1e-4)


def test_double_pole_starts_at_4_degrees_and_fails_beyond_36():
    task = task_of({"name": "double-pole"})
    np.testing.assert_array_equal(task.fixed_start, [0.0, 0.0, math.radians(4.0), 0.0, 0.0, 0.0])
    lim = math.radians(36.0)
    for idx in (2, 4):
        for sign in (1.0, -1.0):
            s = np.zeros(6)
            s[idx] = sign * (lim - 1e-9)
            assert not cartpole.failed(s, task.params)
            s[idx] = sign * (lim + 1e-9)
            assert cartpole.failed(s, task.params)
    s = np.zeros(6)
    s[0] = 2.4
    assert not cartpole.failed(s, task.params)
    s[0] = -2.4 - 1e-9
    assert cartpole.failed(s, task.params)


def test_single_pole_fails_beyond_12_degrees():
    task = task_of({"name": "single-pole"})
    s = np.array([0.0, 0.0, math.radians(12.0) - 1e-9, 0.0])
    assert not cartpole.failed(s, task.params)
    s[2] = math.radians(12.0) + 1e-9
    assert cartpole.failed(s, task.params)


def test_double_pole_constant_push_fails_at_the_first_state_past_a_limit():
    """An all-zero RNN outputs tanh(0) = 0 -> boolean false -> -10 N every step. The rollout ends at the first
    state with a pole past 36 degrees or the cart off the track, and that step earns no reward."""
    spec = spec_of({"name": "double-pole"})
    task = build_task(spec.plant)
    model = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
    genome = np.zeros(model.layout.size)
    rows, fitness, steps, status = trace(task, model, genome, max_steps=1000)
    assert status == kinds.STATUS_FAILED
    assert rows.shape[0] == steps + 1 and fitness == steps > 0
    n_obs = task.obs_spec.shape[0]
    np.testing.assert_array_equal(rows[:, 6 + n_obs], -10.0)
    lim = math.radians(36.0)

    def bad(s):
        return abs(s[0]) > 2.4 or abs(s[2]) > lim or abs(s[4]) > lim
    assert bad(rows[-1]) and not any(bad(r) for r in rows[:-1])
    np.testing.assert_array_equal(rows[:-1, 6 + n_obs + 1], 1.0)
    assert rows[-1, 6 + n_obs + 1] == 0.0


# ---- acrobot physics ----------------------------------------------------------------------------------------
def test_reference_energy_is_conserved_by_the_full_lagrangian_acrobot():
    """Validates Acrobot.energy and the integrator: with the m2 l1 lc2 theta1'^2 sin theta2 term of the
    Sutton & Barto (1998) form, zero torque conserves energy to 1e-6 of the swing energy over 20 s."""
    plant = ref.Acrobot(centrifugal_term=True)
    s = [1.0, 0.5, 0.0, 0.0]
    e0, e_min = plant.energy(s), plant.energy([0.0] * 4)
    drift = 0.0
    for _ in range(400):
        s = plant.step(s, 0.0)
        drift = max(drift, abs(plant.energy(s) - e0))
    assert drift < 1e-5 * (e0 - e_min)


@pytest.mark.parametrize("start", [[0.1, 0.05, 0.0, 0.0], [0.05, -0.03, 0.0, 0.0], [-0.08, 0.1, 0.0, 0.0]])
def test_acrobot_zero_torque_conserves_energy_approximately(start):
    """The §2.1.3 equations (Sutton 1996 form, as printed) omit the m2 l1 lc2 theta1'^2 sin theta2 term, which
    is third order in the amplitude: for small swings, with the velocities far below their bounds, the energy
    stays within 1% of the swing energy over 20 s."""
    params = acrobot.make_params()
    plant = ref.Acrobot()
    s = np.array(start, dtype=np.float64)
    work = np.zeros((5, 4))
    e0, e_min = plant.energy(list(s)), plant.energy([0.0] * 4)
    drift = 0.0
    for _ in range(400):
        acrobot.step(s, params, 0.0, work)
        assert abs(s[2]) < 4 * math.pi and abs(s[3]) < 9 * math.pi
        drift = max(drift, abs(plant.energy(list(s)) - e0))
    assert drift < 0.01 * (e0 - e_min)


def test_acrobot_large_swings_gain_energy_as_printed_equations_lack_the_centrifugal_term():
    """Documents the consequence of the printed (Sutton 1996) equations: from (1, 0.5) rad at rest with zero
    torque the energy drifts by more than the whole swing energy in 20 s, while the full-Lagrangian reference
    conserves it. If plants/acrobot.py gains the missing term, this test (and the golden one) must change."""
    params = acrobot.make_params()
    plant = ref.Acrobot()
    s = np.array([1.0, 0.5, 0.0, 0.0])
    work = np.zeros((5, 4))
    e0, e_min = plant.energy(list(s)), plant.energy([0.0] * 4)
    drift = 0.0
    for _ in range(400):
        acrobot.step(s, params, 0.0, work)
        drift = max(drift, abs(plant.energy(list(s)) - e0))
    assert drift > 0.5 * (e0 - e_min)


def test_acrobot_velocity_bounds_inside_the_derivative_and_after_each_step():
    params = acrobot.make_params()
    out = np.zeros(4)
    acrobot.derivative(np.array([0.2, -0.1, 20.0, -40.0]), params, 1.0, out)
    assert out[0] == 4 * math.pi and out[1] == -9 * math.pi
    s = np.array([0.2, -0.1, 20.0, -40.0])
    work = np.zeros((5, 4))
    for t in range(400):
        acrobot.step(s, params, three_way(t), work)
        assert abs(s[2]) <= 4 * math.pi and abs(s[3]) <= 9 * math.pi


def test_acrobot_goal_is_the_tip_one_link_above_the_bar():
    # tip height -(cos t1 + cos(t1 + t2)): straight up is 2 m, horizontal upper link with the lower one up 1 m
    assert acrobot.goal_reached(np.array([math.pi, 0.0, 0.0, 0.0]))
    assert not acrobot.goal_reached(np.array([0.0, 0.0, 0.0, 0.0]))
    assert not acrobot.goal_reached(np.array([math.pi / 2, math.pi / 2, 0.0, 0.0]))   # exactly 1 m: not above
    assert acrobot.goal_reached(np.array([math.pi / 2 + 0.01, math.pi / 2, 0.0, 0.0]))


# ---- mountain car -------------------------------------------------------------------------------------------
def test_mountain_car_left_bound_resets_velocity():
    s = np.array([-1.15, -0.07])
    mountain_car.step(s, -1.0)
    assert s[0] == -1.2 and s[1] == 0.0
    assert ref.MountainCar().step([-1.15, -0.07], -1.0) == [-1.2, 0.0]
    s = np.array([-1.2, 0.0])                   # at the wall, pushed away from it: leaves with v > 0
    mountain_car.step(s, 1.0)
    assert s[0] > -1.2 and s[1] > 0.0


def test_mountain_car_velocity_bound_and_right_bound():
    s = np.array([-0.9, 0.07])                  # the slope and the engine both push right
    mountain_car.step(s, 1.0)
    assert s[1] == 0.07 and s[0] == pytest.approx(-0.83, abs=1e-15)
    s = np.array([-0.3, -0.07])                 # the slope and the engine both push left
    mountain_car.step(s, -1.0)
    assert s[1] == -0.07
    s = np.array([0.48, 0.05])
    mountain_car.step(s, 1.0)
    assert s[0] == 0.5 and mountain_car.goal_reached(s)
    assert not mountain_car.goal_reached(np.array([0.4999, 0.07]))


def test_mountain_car_slope_has_the_minus_sign():
    """Sutton & Barto: the hill is sin 3x, the slope force -0.0025 cos 3x; at rest at x = 0 the car rolls left."""
    s = np.array([0.0, 0.0])
    mountain_car.step(s, 0.0)
    assert s[1] == pytest.approx(-0.0025, abs=1e-15)
    s = np.array([-math.pi / 6, 0.0])           # the valley bottom: no slope force
    mountain_car.step(s, 0.0)
    assert abs(s[1]) < 1e-15


# ---- non-finite states --------------------------------------------------------------------------------------
NAN_PLANTS = [{"name": "single-pole"}, {"name": "double-pole"}, {"name": "acrobot"}, {"name": "mountain-car"},
              {"name": "pattern", "pattern": 1}]


@pytest.mark.parametrize("plant", NAN_PLANTS)
@pytest.mark.parametrize("model", ["imro", "rnn"])
def test_nan_start_state_gives_minus_inf_and_status_nan(plant, model):
    spec = spec_of(plant, {"name": model})
    task = build_task(spec.plant)
    m = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
    genomes = m.random(np.random.default_rng(3), 3)
    starts = task.starts(0, 0, np.arange(3))
    starts[1, -1] = np.nan                       # a single non-finite component (for the acrobot: a velocity)
    ev = evaluate(task, m, genomes, starts)
    assert ev.fitness[1] == -np.inf and ev.status[1] == kinds.STATUS_NAN
    assert ev.steps[1] == 1                      # detected after the first step
    assert not ev.success[1]
    assert ev.reasons()[1] == kinds.STATUS_NAMES[kinds.STATUS_NAN]
    assert np.isfinite(ev.fitness[[0, 2]]).all() and (ev.status[[0, 2]] != kinds.STATUS_NAN).all()


NAN_POSITIONS = [("imro", "in0.beta"), ("imro", "reg0.tau"), ("imro", "out0.gamma"), ("rnn", "n0.w[0]"),
                 ("rnn", "n4.w[2]")]


@pytest.mark.parametrize("plant, model, position", [
    (plant, model, pos) for plant in NAN_PLANTS for model, pos in NAN_POSITIONS
    if not (plant["name"] == "pattern" and pos == "in0.beta")])          # patterns have no inputs
def test_nan_genome_gives_minus_inf_and_status_nan(plant, model, position):
    spec = spec_of(plant, {"name": model})
    task = build_task(spec.plant)
    m = build_model(spec.model, task.n_inputs, task.n_outputs, task.real_outputs)
    assert position in m.layout.names
    genomes = m.random(np.random.default_rng(4), 3)
    starts = task.starts(0, 0, np.arange(3))
    clean = evaluate(task, m, genomes, starts)
    genomes[1, m.layout.names.index(position)] = np.nan
    ev = evaluate(task, m, genomes, starts)
    assert ev.fitness[1] == -np.inf and ev.status[1] == kinds.STATUS_NAN and not ev.success[1]
    np.testing.assert_array_equal(ev.fitness[[0, 2]], clean.fitness[[0, 2]])
    np.testing.assert_array_equal(ev.status[[0, 2]], clean.status[[0, 2]])


def test_evaluation_seeds_are_the_vectorised_splitmix64_finaliser():
    """The compiled seeds equal the numpy formulation (and so every stored FGRN and random-start result)."""
    from plants.registry import _run_key, evaluation_seeds
    for seed, run in [(0, 0), (1, 7), (2 ** 40, 3)]:
        idx = np.random.default_rng(seed % 97).integers(0, 10 ** 9, 500)
        z = _run_key(seed, run) + idx.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        want = ((z ^ (z >> np.uint64(31))) >> np.uint64(1)).astype(np.int64)
        assert np.array_equal(evaluation_seeds(seed, run, idx), want)
    assert evaluation_seeds(1, 2, [0, 1]).tolist() == [1114278349349615231, 923247314037490038]
