"""Plain-Python reference implementations, written from the thesis equations, to cross-check the compiled code.

Only the ``math`` module, lists and small objects: no numpy, no numba, no import of the project's compiled
modules. The code is deliberately organised differently from the numba kernels (objects, per-protein lists,
returned copies instead of in-place array updates) so that agreement is a genuine cross-check:

- :class:`CartPoles`  - a cart with N poles, Gomez et al. equations (§2.1.2, Tables 2.1-2.2), RK4 with two
  0.01 s sub-steps per 0.02 s control step;
- :class:`Acrobot`    - Sutton's acrobot (§2.1.3, Table 2.4), RK4 with two 0.025 s sub-steps, velocities bounded
  inside the derivative and after each sub-step;
- :class:`MountainCar` - §2.1.4, with the minus sign on 0.0025 cos 3x (Sutton & Barto);
- :class:`IMRO`       - the IMRO controller (§6.1-6.3, Alg. 6.1) on the flat genome layout of ``models.imro``,
  decoded into gene objects, with a plain list of protein objects merged per §6.2;
- :class:`RNN`        - the fully recurrent tanh network of §4.6 on the ``models.rnn`` layout;
- :func:`rollout`     - the evaluation loop with the semantics of ``workers.rollout.rollout``;
- :func:`task_from_spec` - the observation scalings (Tables 4.1-4.4, §2.1.3, §2.1.4), action scheme, start state
  and step budget of a plant spec, derived independently of ``plants.registry``.
"""
from __future__ import annotations

import math

# ---- integer codes (must equal plants.kinds; asserted by the tests) -------------------------------------------
PLANT_CARTPOLE, PLANT_ACROBOT, PLANT_MOUNTAIN_CAR, PLANT_PATTERN, PLANT_PI = 0, 1, 2, 3, 4
ACTION_BANG_BANG, ACTION_REAL, ACTION_ARGMAX3, ACTION_PATTERN, ACTION_PI_BITS, ACTION_PI_SERIES = 0, 1, 2, 3, 4, 5
PI_50 = "3.14159265358979323846264338327950288419716939937510"
STATUS_TIMEOUT, STATUS_FAILED, STATUS_GOAL, STATUS_NAN = 0, 1, 2, 3

# IMRO option codes (dims[4:7] of models.imro: output mode, boolean rule, protein ageing order)
OUTPUT_BOOLEAN, OUTPUT_REAL = 0, 1
BOOLEAN_GAMMA, BOOLEAN_ACTIVE = 0, 1
AGEING_THESIS, AGEING_PPSN2012 = 0, 1

# Activation patterns of Fig. 6.5 (Bentley 2004): one string per output gene, '+' = active.
PATTERNS = {
    1: ("+-+-+", "-+-+-"),
    2: ("+---+", "-+++-"),
    3: ("----++++----++++",),
}


def _sin(x: float) -> float:
    return math.sin(x) if math.isfinite(x) else math.nan


def _cos(x: float) -> float:
    return math.cos(x) if math.isfinite(x) else math.nan


def _tanh(x: float) -> float:
    return math.tanh(x)


def _rk4(f, y: list, h: float) -> list:
    """One classical fourth-order Runge-Kutta step of dy/dt = f(y) (f returns a list)."""
    k1 = f(y)
    k2 = f([yi + 0.5 * h * ki for yi, ki in zip(y, k1)])
    k3 = f([yi + 0.5 * h * ki for yi, ki in zip(y, k2)])
    k4 = f([yi + h * ki for yi, ki in zip(y, k3)])
    return [yi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d) for yi, a, b, c, d in zip(y, k1, k2, k3, k4)]


# ---- pole balancing -----------------------------------------------------------------------------------------
class Pole:
    """One pole: mass m (kg), half-length l (m), hinge friction mu_p."""

    __slots__ = ("m", "l", "mu")

    def __init__(self, mass: float, half_length: float, friction: float):
        self.m = mass
        self.l = half_length
        self.mu = friction


class CartPoles:
    """A cart with N poles on a track (Gomez et al. 2008 equations, §2.1.2).

    State: [x, x', theta_1, theta_1', ..., theta_N, theta_N'].
    """

    def __init__(self, full_lengths, masses, angle_limit_deg: float, *, force: float = 10.0,
                 cart_mass: float = 1.0, cart_friction: float = 0.00005, pole_friction: float = 0.000002,
                 gravity: float = -9.8, control_dt: float = 0.02, substeps: int = 2, track: float = 2.4):
        self.poles = [Pole(m, length / 2.0, pole_friction) for length, m in zip(full_lengths, masses)]
        self.cart_mass = cart_mass
        self.mu_c = cart_friction
        self.g = gravity
        self.force = force
        self.h = control_dt / substeps
        self.substeps = substeps
        self.track = track
        self.angle_limit = angle_limit_deg * math.pi / 180.0

    @property
    def dim(self) -> int:
        return 2 + 2 * len(self.poles)

    def accelerations(self, xdot: float, thetas: list, omegas: list, F: float):
        """(h'', [theta_i'']) from the §2.1.2 equations."""
        g = self.g
        sgn = (xdot > 0.0) - (xdot < 0.0)
        eff_force = []
        eff_mass = []
        for p, th, om in zip(self.poles, thetas, omegas):
            hinge = p.mu * om / (p.m * p.l)
            eff_force.append(p.m * p.l * om * om * _sin(th) + 0.75 * p.m * _cos(th) * (hinge + g * _sin(th)))
            eff_mass.append(p.m * (1.0 - 0.75 * _cos(th) * _cos(th)))
        hdd = (F - self.mu_c * sgn + sum(eff_force)) / (self.cart_mass + sum(eff_mass))
        tdd = [-3.0 / (4.0 * p.l) * (hdd * _cos(th) + g * _sin(th) + p.mu * om / (p.m * p.l))
               for p, th, om in zip(self.poles, thetas, omegas)]
        return hdd, tdd

    def derivative(self, s: list, F: float) -> list:
        thetas = s[2::2]
        omegas = s[3::2]
        hdd, tdd = self.accelerations(s[1], thetas, omegas, F)
        out = [s[1], hdd]
        for om, acc in zip(omegas, tdd):
            out += [om, acc]
        return out

    def step(self, s: list, F: float) -> list:
        """State after one control step (a new list)."""
        y = [float(v) for v in s]
        for _ in range(self.substeps):
            y = _rk4(lambda z: self.derivative(z, F), y, self.h)
        return y

    def failed(self, s: list) -> bool:
        return abs(s[0]) > self.track or any(abs(th) > self.angle_limit for th in s[2::2])

    def energy(self, s: list) -> float:
        """Mechanical energy of the frictionless system (J); see tests/test_plants.py for the derivation.

        Each pole is a uniform rod (inertia m l^2 / 3 about its centre, l the half-length); with G = -g:
        E = 1/2 (M + sum m_i) x'^2 + sum_i [m_i l_i x' theta_i' cos theta_i + 2/3 m_i l_i^2 theta_i'^2
            + m_i G l_i cos theta_i].
        """
        G = -self.g
        x_dot = s[1]
        e = 0.5 * (self.cart_mass + sum(p.m for p in self.poles)) * x_dot * x_dot
        for p, th, om in zip(self.poles, s[2::2], s[3::2]):
            e += p.m * p.l * x_dot * om * math.cos(th) + (2.0 / 3.0) * p.m * p.l * p.l * om * om
            e += p.m * G * p.l * math.cos(th)
        return e


def single_pole(full_length: float = 1.0) -> CartPoles:
    return CartPoles((full_length,), (0.1,), 12.0)


def double_pole() -> CartPoles:
    return CartPoles((1.0, 0.1), (0.1, 0.01), 36.0)


# ---- acrobot ------------------------------------------------------------------------------------------------
class Acrobot:
    """Sutton's acrobot (§2.1.3). State [theta_1, theta_2, theta_1', theta_2'].

    The §2.1.3 equations are those of Sutton (1996), whose theta_2'' numerator lacks the centrifugal term
    -m2 l1 lc2 theta_1'^2 sin theta_2 of the full Lagrangian (present in Sutton & Barto 1998); with
    ``centrifugal_term=True`` it is added, giving an energy-conserving model used to validate :meth:`energy`.
    """

    def __init__(self, *, m1=1.0, m2=1.0, l1=1.0, lc1=0.5, lc2=0.5, i1=1.0, i2=1.0, g=9.8,
                 control_dt=0.05, substeps=2, v1_max=4.0 * math.pi, v2_max=9.0 * math.pi,
                 centrifugal_term=False):
        self.centrifugal_term = centrifugal_term
        self.m1, self.m2, self.l1, self.lc1, self.lc2 = m1, m2, l1, lc1, lc2
        self.i1, self.i2, self.g = i1, i2, g
        self.h = control_dt / substeps
        self.substeps = substeps
        self.v1_max, self.v2_max = v1_max, v2_max
        self.dim = 4
        self.force = 1.0

    @staticmethod
    def _clip(v: float, lim: float) -> float:
        if v > lim:
            return lim
        if v < -lim:
            return -lim
        return v

    def derivative(self, s: list, tau: float) -> list:
        m1, m2, l1, lc1, lc2, i1, i2, g = self.m1, self.m2, self.l1, self.lc1, self.lc2, self.i1, self.i2, self.g
        t1, t2 = s[0], s[1]
        w1 = self._clip(s[2], self.v1_max)
        w2 = self._clip(s[3], self.v2_max)
        d1 = m1 * lc1 ** 2 + m2 * (l1 ** 2 + lc2 ** 2 + 2.0 * l1 * lc2 * _cos(t2)) + i1 + i2
        d2 = m2 * (lc2 ** 2 + l1 * lc2 * _cos(t2)) + i2
        phi2 = m2 * lc2 * g * _cos(t1 + t2 - math.pi / 2.0)
        phi1 = (-m2 * l1 * lc2 * w2 * w2 * _sin(t2) - 2.0 * m2 * l1 * lc2 * w2 * w1 * _sin(t2)
                + (m1 * lc1 + m2 * l1) * g * _cos(t1 - math.pi / 2.0) + phi2)
        num = tau + d2 / d1 * phi1 - phi2
        if self.centrifugal_term:
            num = tau + d2 / d1 * phi1 - m2 * l1 * lc2 * w1 * w1 * _sin(t2) - phi2
        acc2 = num / (m2 * lc2 ** 2 + i2 - d2 * d2 / d1)
        acc1 = -(d2 * acc2 + phi1) / d1
        return [w1, w2, acc1, acc2]

    def step(self, s: list, tau: float) -> list:
        y = [float(v) for v in s]
        for _ in range(self.substeps):
            y = _rk4(lambda z: self.derivative(z, tau), y, self.h)
            y[2] = self._clip(y[2], self.v1_max)
            y[3] = self._clip(y[3], self.v2_max)
        return y

    def goal(self, s: list) -> bool:
        """Tip more than one link (1 m) above the bar."""
        return -self.l1 * _cos(s[0]) - self.l1 * _cos(s[0] + s[1]) > self.l1

    def energy(self, s: list) -> float:
        """Kinetic + potential energy (J), heights measured upwards from the bar."""
        t1, t2, w1, w2 = s
        m1, m2, l1, lc1, lc2, i1, i2, g = self.m1, self.m2, self.l1, self.lc1, self.lc2, self.i1, self.i2, self.g
        d11 = m1 * lc1 ** 2 + m2 * (l1 ** 2 + lc2 ** 2 + 2.0 * l1 * lc2 * math.cos(t2)) + i1 + i2
        d12 = m2 * (lc2 ** 2 + l1 * lc2 * math.cos(t2)) + i2
        d22 = m2 * lc2 ** 2 + i2
        kinetic = 0.5 * d11 * w1 * w1 + d12 * w1 * w2 + 0.5 * d22 * w2 * w2
        potential = -m1 * g * lc1 * math.cos(t1) - m2 * g * (l1 * math.cos(t1) + lc2 * math.cos(t1 + t2))
        return kinetic + potential


# ---- mountain car -------------------------------------------------------------------------------------------
class MountainCar:
    """§2.1.4 (Sutton & Barto 1998). State [x, x']."""

    x_min, x_max, v_max = -1.2, 0.5, 0.07
    dim = 2
    force = 1.0

    def step(self, s: list, a: float) -> list:
        x, v = float(s[0]), float(s[1])
        v = v + 0.001 * a - 0.0025 * _cos(3.0 * x)
        v = max(-self.v_max, min(self.v_max, v)) if v == v else v
        x = x + v
        if x <= self.x_min:        # the left wall stops the car
            x, v = self.x_min, 0.0
        elif x > self.x_max:
            x = self.x_max
        return [x, v]

    def goal(self, s: list) -> bool:
        return s[0] >= self.x_max


# ---- tasks from specs ---------------------------------------------------------------------------------------
class ReferenceTask:
    """What a rollout needs, derived from a plant spec without plants.registry."""

    def __init__(self, plant, system, obs_rows, action_mode, max_steps, start, target=None, n_outputs=1,
                 damping=False, handstand=None):
        self.damping = damping              # pole balancing: Gruau et al. (1996)'s damping fitness
        self.handstand = handstand          # acrobot: (tolerance rad, hold steps) of the handstand task, or None
        self.plant = plant
        self.system = system
        self.obs_rows = obs_rows            # [(kind, state index, scale, offset)]: 0 linear, 1 sin, 2 cos
        self.action_mode = action_mode
        self.max_steps = max_steps
        self.start = start
        self.target = target or []
        self.n_outputs = n_outputs

    @property
    def n_inputs(self) -> int:
        return len(self.obs_rows)


def task_from_spec(spec) -> ReferenceTask:
    """A plant spec (protocol.spec PoleSpec / AcrobotSpec / MountainCarSpec / PatternSpec) as a ReferenceTask."""
    name = spec.name
    if name in ("single-pole", "double-pole"):
        if name == "single-pole":
            system = single_pole(spec.pole_length)
            scales = [(0, 1 / 2.4), (1, 1 / 6.0), (2, 1 / (12 * math.pi / 180)), (3, 1 / 6.0)]    # Table 4.1
            start = [0.0, 0.0, 0.0, 0.0]
        else:
            system = double_pole()
            scales = [(0, 1 / 2.4), (1, 1 / 6.0), (2, 1 / (36 * math.pi / 180)), (3, 1 / 6.0),     # Table 4.3
                      (4, 1 / (36 * math.pi / 180)), (5, 1 / 24.0)]
            start = [0.0, 0.0, 4.0 * math.pi / 180.0, 0.0, 0.0, 0.0]   # long pole at 4 degrees (§2.1.2)
        if not spec.velocities:                                        # Tables 4.2 / 4.4: positions only
            scales = [(i, sc) for i, sc in scales if i == 0 or i % 2 == 0]
        if spec.input_range == "unit":                                 # [-1, 1] mapped linearly to [0, 1]
            rows = [(0, i, 0.5 * sc, 0.5) for i, sc in scales]
        else:
            rows = [(0, i, sc, 0.0) for i, sc in scales]
        mode = ACTION_REAL if spec.output == "real" else ACTION_BANG_BANG
        steps = spec.success_steps or (120_000 if spec.start == "random" else 100_000)
        return ReferenceTask(PLANT_CARTPOLE, system, rows, mode, steps, start, damping=spec.fitness == "damping")
    if name == "acrobot":
        rows = [(1, 0, 0, 0), (2, 0, 0, 0), (1, 1, 0, 0), (2, 1, 0, 0),
                (0, 2, 1 / (4 * math.pi), 0.0), (0, 3, 1 / (9 * math.pi), 0.0)]
        system = Acrobot()
        system.force = spec.torque
        hand = (spec.handstand_tolerance, spec.handstand_steps) if spec.task == "handstand" else None
        return ReferenceTask(PLANT_ACROBOT, system, rows, ACTION_ARGMAX3, spec.max_steps, [0.0] * 4,
                             n_outputs=3, handstand=hand)
    if name == "mountain-car":
        mc = MountainCar()
        span = mc.x_max - mc.x_min
        rows = [(0, 0, 1 / span, -mc.x_min / span), (0, 1, 1 / (2 * mc.v_max), 0.5)]   # both into [0, 1]
        return ReferenceTask(PLANT_MOUNTAIN_CAR, mc, rows, ACTION_ARGMAX3, spec.max_steps, [0.0, 0.0],
                             n_outputs=3)
    if name == "pattern":
        target = [[1.0 if c == "+" else 0.0 for c in row] for row in PATTERNS[spec.pattern]]
        return ReferenceTask(PLANT_PATTERN, None, [], ACTION_PATTERN, len(target[0]), [0.0], target,
                             n_outputs=len(target))
    if name == "pi":
        if spec.mode == "binary":
            from fractions import Fraction
            x, bits = Fraction(PI_50), []
            for k in range(spec.iterations):
                w = Fraction(2) ** (1 - k)
                bits.append(1.0 if x >= w else 0.0)
                x -= w if x >= w else 0
            return ReferenceTask(PLANT_PI, None, [], ACTION_PI_BITS, spec.iterations, [0.0], [bits])
        return ReferenceTask(PLANT_PI, None, [], ACTION_PI_SERIES, spec.iterations, [0.0])
    raise ValueError(f"unknown plant {name!r}")


def pi_series_error(outputs_per_step) -> float:
    """|p - pi| of §3.3.2 computed exactly with fractions (outputs_per_step: every behavioural output per step)."""
    from fractions import Fraction
    p, prod = Fraction(0), Fraction(1)
    for outs in outputs_per_step:
        if len(outs) < 2:
            continue
        if outs[0] != 0.0:
            prod *= Fraction(outs[0])
        p += sum(Fraction(v) for v in outs[1:]) / (len(outs) - 1) / prod
    return float(abs(p - Fraction(PI_50)))


def observe(state: list, rows) -> list:
    out = []
    for kind, idx, scale, offset in rows:
        v = state[int(idx)]
        if kind == 0:
            out.append(v * scale + offset)
        elif kind == 1:
            out.append(_sin(v))
        else:
            out.append(_cos(v))
    return out


def action(mode: int, outputs: list, magnitude: float) -> float:
    """Controller outputs -> plant action (bang-bang, real force §7.2, bang-zero-bang argmax)."""
    if mode == ACTION_BANG_BANG:
        return magnitude if outputs[0] > 0.5 else -magnitude
    if mode == ACTION_REAL:
        r = min(max(outputs[0], 0.0), 1.0)
        return (2.0 * r - 1.0) * magnitude
    padded = list(outputs[:3]) + [0.0] * (3 - len(outputs[:3]))
    best = 0
    for k in (1, 2):
        if padded[k] > padded[best]:     # ties go to the first
            best = k
    return (0.0, -magnitude, magnitude)[best]


# ---- IMRO ---------------------------------------------------------------------------------------------------
def activation(m: float, alpha: float, theta: float) -> float:
    """§6.3.2, with the two edge cases of the compiled code (a step for theta ~ 1; 0 for theta ~ -0)."""
    v = (_tanh(alpha * m) + 1.0) / 2.0
    if theta >= 0.0:
        if theta >= 0.999999:
            return 1.0 if v >= theta else 0.0
        return (max(v, theta) - theta) / (1.0 - theta)
    if abs(theta) <= 1e-7:
        return 0.0
    return min(v, abs(theta)) / abs(theta)


def scalar_output(a: float, gamma: float, real: bool) -> float:
    """§6.3.4; the real branch for gamma < 0 is the ppsn2012 -(min(a, -gamma) + gamma)."""
    if not real:
        ok = a >= gamma if gamma >= 0.0 else a <= -gamma
        return 1.0 if ok else 0.0
    if gamma >= 0.0:
        return max(a - gamma, 0.0)
    return -(min(a, -gamma) + gamma)


class Protein:
    __slots__ = ("levels", "value", "ttl", "source")

    def __init__(self, levels, value, ttl, source):
        self.levels = levels
        self.value = value
        self.ttl = ttl
        self.source = source

    def __repr__(self):
        return f"Protein({self.source}, v={self.value:.4g}, ttl={self.ttl})"


class InputGene:
    def __init__(self, levels, beta):
        self.levels, self.beta = levels, beta


class RegulatoryGene:
    def __init__(self, mask, weights, alpha, theta, levels, beta, tau, pairs=([], [])):
        self.mask, self.weights, self.alpha, self.theta = mask, weights, alpha, theta
        self.levels, self.beta, self.tau = levels, beta, tau
        self.pairs = pairs                        # sigma-pi (§8.2): (pair mask P, pair weights V)


class OutputGene:
    def __init__(self, mask, weights, alpha, theta, gamma, pairs=([], [])):
        self.mask, self.weights, self.alpha, self.theta, self.gamma = mask, weights, alpha, theta, gamma
        self.pairs = pairs


def merge(proteins: list, n: int, reserved=()) -> list:
    """§6.2: per position, the mean value of the proteins with the highest level > 0 (else 0); at ``reserved``
    positions (§8.2's receptor) only regulatory proteins take part."""
    state = []
    for j in range(n):
        best = 0.0
        winners = []
        for p in proteins:
            if j in reserved and p.source.startswith("in"):
                continue
            lvl = p.levels[j]
            if lvl > best:
                best = lvl
                winners = [p]
            elif lvl == best and lvl > 0.0:
                winners.append(p)
        state.append(sum(p.value for p in winners) / len(winners) if winners else 0.0)
    return state


def matching_score(mask, weights, state, pairs=([], [])) -> float:
    """§6.3.1: m = sum_j M_j W_j S_j; then the sigma-pi terms (§8.2) sum_{j<k} P_jk V_jk S_j S_k, the pairs
    (j, k) in the order j = 0, k = 1..N-1; j = 1, k = 2..N-1; ..."""
    m = 0.0
    for mj, wj, sj in zip(mask, weights, state):
        if mj > 0.5:
            m += wj * sj
    pair_mask, pair_weights = pairs
    at = [(j, k) for j in range(len(state)) for k in range(j + 1, len(state))]
    for pm, v, (j, k) in zip(pair_mask, pair_weights, at):
        if pm > 0.5:
            m += v * state[j] * state[k]
    return m


class IMRO:
    """IMRO controller (Alg. 6.1) on a flat genome laid out as models.imro (inputs, regulatory, outputs)."""

    def __init__(self, genome, dims, level_width: int | None = None):
        genome = [float(v) for v in genome]
        dims = [int(d) for d in dims]
        self.n_in, self.n_reg, self.n_out, self.n, mode = dims[:5]
        lw = level_width or self.n          # length of the protein level arrays (§7.1: 224)
        self.real = mode == OUTPUT_REAL
        self.boolean_active = len(dims) > 5 and dims[5] == BOOLEAN_ACTIVE
        self.age_first = len(dims) > 6 and dims[6] == AGEING_PPSN2012
        self.iterations = dims[7] if len(dims) > 8 else 1      # §8.2: iterations per control step
        self.iteration_mean = len(dims) > 8 and dims[8] == 1
        n = self.n
        q = n * (n - 1) // 2 if len(dims) > 9 and dims[9] == 1 else 0     # §8.2: sigma-pi pairs
        pos = 0

        def take(k):
            nonlocal pos
            out = genome[pos:pos + k]
            pos += k
            return out

        self.inputs = []
        for _ in range(self.n_in):
            levels = take(lw)
            (beta,) = take(1)
            self.inputs.append(InputGene(levels, beta))
        self.regulatory = []
        for _ in range(self.n_reg):
            mask, weights = take(n), take(n)
            alpha, theta = take(2)
            levels = take(lw)
            beta, tau = take(2)
            pairs = (take(q), take(q))
            self.regulatory.append(RegulatoryGene(mask, weights, alpha, theta, levels, beta, tau, pairs))
        self.outputs = []
        for _ in range(self.n_out):
            mask, weights = take(n), take(n)
            alpha, theta, gamma = take(3)
            pairs = (take(q), take(q))
            self.outputs.append(OutputGene(mask, weights, alpha, theta, gamma, pairs))
        receptor = take(n) if len(dims) > 10 and dims[10] == 1 else []       # §8.2: the receptor mask
        self.reserved = {j for j, r in enumerate(receptor) if r > 0.5}
        # §8.2: a step's iterations stop once output 0 exceeds eta (the genome's last value)
        self.eta = take(1)[0] if len(dims) > 11 and dims[11] == 1 else None
        if pos != len(genome):
            raise ValueError(f"genome has {len(genome)} values, the layout {pos}")
        self.proteins: list[Protein] = []
        self.state = [0.0] * n
        self.activations: list[float] = []

    def reset(self) -> None:
        self.proteins = []
        self.state = [0.0] * self.n

    def _cell_state(self) -> list:
        return merge(self.proteins, self.n, self.reserved)

    def _age(self) -> None:
        for p in self.proteins:
            p.ttl -= 1
        self.proteins = [p for p in self.proteins if p.ttl > 0]

    def step(self, inputs) -> list:
        """One control step: ``iterations`` passes of Alg. 6.1 on the same inputs (fewer when output 0 of a pass
        exceeds eta); the last outputs or their mean over the passes run (summed in iteration order, then divided)."""
        outs = self._iterate(inputs)
        last, ran = outs, 1
        while ran < self.iterations and not (self.eta is not None and last[0] > self.eta):
            last = self._iterate(inputs)
            outs = [a + b for a, b in zip(outs, last)] if self.iteration_mean else last
            ran += 1
        return [o / ran for o in outs] if self.iteration_mean else outs

    def _iterate(self, inputs) -> list:
        if self.age_first:                        # the ppsn2012 order: age, inputs, merge, regulate
            self._age()
        for i, (gene, x) in enumerate(zip(self.inputs, inputs)):
            self.proteins.append(Protein(gene.levels, gene.beta * x, 1, f"in{i}"))
        state = self._cell_state()
        self.state = state
        if not self.age_first:                    # Alg. 6.1: inputs, merge, age, regulate
            self._age()
        emitted = []
        self.activations = []
        for g, gene in enumerate(self.regulatory):
            a = activation(matching_score(gene.mask, gene.weights, state, gene.pairs), gene.alpha, gene.theta)
            self.activations.append(a)
            tau = math.floor(gene.tau)
            if a > 1e-9 and tau >= 1:
                emitted.append(Protein(gene.levels, gene.beta * a, tau, f"reg{g}"))
        outs = []
        for gene in self.outputs:
            a = activation(matching_score(gene.mask, gene.weights, state, gene.pairs), gene.alpha, gene.theta)
            self.activations.append(a)
            if a <= 0.0:
                outs.append(0.0)                  # a deactivated output gene outputs 0 (§6.1.2)
            elif not self.real and self.boolean_active:
                outs.append(1.0)
            else:
                outs.append(scalar_output(a, gene.gamma, self.real))
        self.proteins.extend(emitted)             # merged from the next step on
        return outs


class IMROLandscape(IMRO):
    """IMRO(Landscape) (§7.1): regulatory levels are 224-long landscape proteins (built by ``bitmap(defn)``), the
    merge runs over the 224 positions and the cell state is the mean of each portion of 224 / N."""

    def __init__(self, genome, dims, bitmap):
        genome = [float(v) for v in genome]
        d = [int(v) for v in dims]
        n_in, n_reg, n = d[0], d[1], d[3]
        self.width = d[7]
        part = self.width // n
        flat = []          # rewrite the genome in the direct layout with expanded levels, then parse as IMRO
        pos = 0
        for _ in range(n_in):
            levels, beta = genome[pos:pos + n], genome[pos + n]
            flat += [lvl for lvl in levels for _ in range(part)] + [beta]
            pos += n + 1
        reg = []
        for _ in range(n_reg):
            g = genome[pos:pos + 2 * n + 10]
            reg.append((g[:2 * n + 2], [float(v) for v in bitmap(g[2 * n + 2:2 * n + 8])], g[2 * n + 8:]))
            pos += 2 * n + 10
        outs = genome[pos:]
        super().__init__(flat + [v for r in reg for v in r[0] + r[1] + r[2]] + outs, d[:7], level_width=self.width)

    def _cell_state(self) -> list:
        wide = merge(self.proteins, self.width)
        part = self.width // self.n
        return [sum(wide[j * part:(j + 1) * part]) / part for j in range(self.n)]


# ---- RNN ----------------------------------------------------------------------------------------------------
class RNN:
    """§4.6: n fully recurrent tanh neurons over [inputs, previous outputs, 1]; neuron k is output k."""

    def __init__(self, genome, dims):
        genome = [float(v) for v in genome]
        self.n_in, self.n, self.n_out, mode = (int(d) for d in dims[:4])
        self.real = mode == 1
        w = self.n_in + self.n + 1
        if len(genome) != self.n * w:
            raise ValueError("genome size does not match the RNN layout")
        self.weights = [genome[k * w:(k + 1) * w] for k in range(self.n)]
        self.y = [0.0] * self.n

    def reset(self) -> None:
        self.y = [0.0] * self.n

    def step(self, inputs) -> list:
        u = list(inputs) + list(self.y) + [1.0]
        self.y = [_tanh(sum(wk * uk for wk, uk in zip(w, u))) for w in self.weights]
        if self.real:
            return [(y + 1.0) / 2.0 for y in self.y[:self.n_out]]
        return [1.0 if y > 0.0 else 0.0 for y in self.y[:self.n_out]]


# ---- FGRN (§3.1, Alg. 4.1 / 3.2) ----------------------------------------------------------------------------
def fractal_bitmap(x: float, y: float, z: float) -> list:
    """§3.1.3 with the original code's pixel rule: 15 x 15 Mandelbrot escape counts (at most 127), 127 - n."""
    out = [0] * 225
    for j in range(15):
        for i in range(15):
            c = complex(x - z / 2 + i * z / 14, y - z / 2 + j * z / 14)
            w, n = c, 0
            while (w.real * w.real + w.imag * w.imag) < 4.0 and n < 127:
                w = w * w + c
                n += 1
            out[j * 15 + i] = 127 - n
    return out


class SplitMix64:
    """The evaluation's random stream (must match models.fgrn._uniform draw for draw)."""

    MASK = (1 << 64) - 1

    def __init__(self, seed: int) -> None:
        self.state = seed & self.MASK

    def uniform(self) -> float:
        self.state = (self.state + 0x9E3779B97F4A7C15) & self.MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & self.MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & self.MASK
        z ^= z >> 31
        return (z >> 11) / 9007199254740992.0


class FGRNGene:
    def __init__(self, record, n_params, bitmap):
        self.type = int(record[0])
        self.at, self.ct = record[1], record[2]
        self.promoter_def = record[3:3 + n_params]
        self.output_def = record[3 + n_params:3 + 2 * n_params]
        self.bitmap = bitmap
        self.concentration = 0.0
        self.output = 0.0
        self.active = False

    def promoter(self):
        return self.bitmap(self.promoter_def)

    def product(self):
        return self.bitmap(self.output_def)


class FGRN:
    """The FGRN controller on the ``models.fgrn`` genome vector, as gene objects and protein lists.

    ``dims`` as models.fgrn (n_in, n_reg, n_out, encoding, portions, P, F, max, input range, CT check, output x,
    real, length, environment first, lone protein keeps its concentration); ``bitmap(definition) -> list`` builds
    a protein (default: fractal proteins)."""

    def __init__(self, genome, dims, seed: int = 0, bitmap=None):
        g = [float(v) for v in genome]
        d = [int(v) for v in dims]
        self.n_in, self.n_out, self.enc, self.p, self.f = d[0], d[2], d[3], d[5], d[6]
        self.range, self.check, self.use_x, self.real, self.length = d[8], bool(d[9]), bool(d[10]), bool(d[11]), d[12]
        self.env_first = bool(d[13]) if len(d) > 13 else False
        self.lone_keeps = bool(d[14]) if len(d) > 14 else False
        self.bitmap = bitmap or (lambda q: fractal_bitmap(*q))
        self.records = [g[1 + k * self.f:1 + (k + 1) * self.f] for k in range(int(g[0]))]
        self.seed = seed

    def reset(self) -> None:
        mk = lambda r: FGRNGene(r, self.p, self.bitmap)  # noqa: E731
        self.env = [mk(r) for r in self.records if int(r[0]) & 8]
        receptors = [mk(r) for r in self.records if int(r[0]) & 4]
        self.reg = [mk(r) for r in self.records if int(r[0]) & 2]
        self.beh = [mk(r) for r in self.records if int(r[0]) & 1]
        mask = receptors[0].product() if receptors else None
        self.env_proteins = []
        self.env_raw = [e.promoter() for e in self.env]      # unmasked (the code masks the merged protein)
        for e in self.env:
            prot = e.promoter()
            if mask is not None:
                prot = [0 if m == 0 else v for v, m in zip(prot, mask)]
            self.env_proteins.append(prot)
            e.concentration = 200.0
        self.reg_products = [r.product() for r in self.reg]
        self.promoters = [q.promoter() for q in self.reg + self.beh]
        self.rng = SplitMix64(self.seed)
        self.first = True

    def _merge(self, proteins):
        """[(protein id, bitmap)] -> (values, winner ids): per pixel the first strictly highest value wins;
        nothing above black leaves (0, None)."""
        values, winners = [], []
        for i in range(self.length):
            best, win = 0, None
            for pid, prot in proteins:
                if prot[i] > best:
                    best, win = prot[i], pid
            values.append(best)
            winners.append(win)
        return values, winners

    def step(self, inputs) -> list:
        if self.first:
            self.first = False
        else:
            for r in self.reg:
                r.concentration = max(0.0, 0.8 * r.concentration - 0.2)
        a, b = {0: (0.5, 0.5), 1: (1.0, 0.0), 2: (1.0, 1.0)}[self.range]
        for k, e in enumerate(self.env[:self.n_in]):
            e.concentration = 200.0 * (a * inputs[k] + b)
        env_v, env_w = self._merge([(("env", k), p) for k, (p, e) in enumerate(zip(self.env_proteins, self.env))
                                    if abs(e.concentration) > 2e-5])
        present = [(("reg", k), p) for k, (p, r) in enumerate(zip(self.reg_products, self.reg))
                   if r.concentration > 2e-5]
        env = [("env-merged", env_v)]
        cyto, winner = self._merge(env + present if self.env_first else present + env)
        winner = [env_w[i] if w == "env-merged" else w for i, w in enumerate(winner)]
        order = [("reg", k) for k in range(len(self.reg))] + [("env", k) for k in range(len(self.env))]
        conc_of = {("reg", k): r.concentration for k, r in enumerate(self.reg)}
        conc_of.update({("env", k): e.concentration for k, e in enumerate(self.env)})
        # the ppsn2012 code merges the present regulatory proteins and the merged environmental protein, but
        # copies the one item when there is only one: a protein keeps its concentration on its black pixels; the
        # merged environmental protein (merged unmasked, then masked) keeps each pixel's winner's concentration
        env_on = [k for k, e in enumerate(self.env) if abs(e.concentration) > 2e-5]
        items = [pid for pid, _ in present] + (["env-merged"] if env_on else [])
        lone_conc = None
        if self.lone_keeps and len(items) == 1:
            if items[0] != "env-merged":
                lone_conc = [conc_of[items[0]]] * self.length
            elif len(env_on) == 1:
                lone_conc = [self.env[env_on[0]].concentration] * self.length
            else:
                _, raw_w = self._merge([(k, self.env_raw[k]) for k in env_on])
                lone_conc = [0.0 if w is None else self.env[w].concentration for w in raw_w]
        for gene, prom in zip(self.reg + self.beh, self.promoters):
            pix = [i for i in range(self.length) if prom[i] != 0]
            dp = float(sum(abs(cyto[i] - prom[i]) for i in pix))
            # the mean concentration over the promoter's pixels, grouped by the protein that won each pixel
            won = [sum(1 for i in pix if winner[i] == pid) for pid in order]
            acc = 0.0
            for pid, count in zip(order, won):
                if count:
                    acc += count * conc_of[pid]
            cbar = acc / len(pix) if pix else 0.0
            if lone_conc is not None:
                cbar = sum(lone_conc[i] for i in pix) / len(pix) if pix else 0.0
            if gene.at >= 0:
                prob = 0.5 + math.tanh((dp - gene.at) / 20.0) / 2.0
            else:
                prob = 0.5 - math.tanh((dp + gene.at) / 20.0) / 2.0
            u = self.rng.uniform()
            if gene in self.reg:
                if u < prob:
                    gene.concentration = min(max(gene.concentration
                                                 + cbar * math.tanh((cbar - gene.ct) / 30.0) / 2.0, 0.0), 200.0)
            else:
                gene.active = False
                if u < prob:
                    if self.check and cbar < gene.ct:
                        gene.output = 0.0
                    else:
                        x = gene.output_def[0] if (self.use_x and self.enc == 0) else 1.0
                        sgn = (gene.at > 0) - (gene.at < 0)
                        gene.output = sgn * (cbar - gene.ct) * x
                        gene.active = True
        n = max(self.n_out, len(self.beh))
        out = []
        for k in range(n):
            if k < len(self.beh):
                out.append(self.beh[k].output if self.real else (1.0 if self.beh[k].active else 0.0))
            else:
                out.append(0.0)
        return out


def controller(kind: str, genome, dims, seed: int = 0):
    """'imro', 'rnn' or 'fgrn' (or the models.registry integer codes 0 / 1 / 2)."""
    if kind in ("imro", 0):
        return IMRO(genome, dims)
    if kind in ("rnn", 1):
        return RNN(genome, dims)
    if kind in ("fgrn", 2):
        return FGRN(genome, dims, seed)
    raise ValueError(f"unknown model {kind!r}")


# ---- rollout ------------------------------------------------------------------------------------------------
class Rollout:
    """Outcome of one reference evaluation; ``rows`` are (state after the step, observation, action, reward)."""

    def __init__(self, fitness, steps, status, rows):
        self.fitness, self.steps, self.status, self.rows = fitness, steps, status, rows

    @property
    def actions(self) -> list:
        return [r[2] for r in self.rows]


def rollout(task: ReferenceTask, ctrl, start=None, max_steps=None, obs_rows=None) -> Rollout:
    """Observe -> controller -> action -> plant -> check, with the fitness rules of workers.rollout:
    pole balancing: steps balanced (the failing step earns nothing); acrobot and mountain car: -1 per step
    before the goal, 0 on it; patterns: matching activations; a non-finite state: -inf."""
    state = [float(v) for v in (task.start if start is None else start)]
    n_steps = task.max_steps if max_steps is None else max_steps
    rows_spec = task.obs_rows if obs_rows is None else obs_rows
    system = task.system
    if system is not None:
        state = state[:system.dim]          # the plant's own entries (a compiled start may carry more)
    magnitude = system.force if task.plant in (PLANT_CARTPOLE, PLANT_ACROBOT) else 1.0
    swings = []                             # damping fitness: |x| + |x'| + |theta_1| + |theta_1'| per balanced step
    hold, longest, highest = 0, 0, -2.0     # handstand: current and longest upright run, highest tip (m)
    ctrl.reset()
    rows = []
    matches = 0
    steps = 0
    status = STATUS_TIMEOUT
    series = []
    for t in range(n_steps):
        obs = observe(state, rows_spec)
        outs = ctrl.step(obs)
        reward = 0.0
        act = 0.0
        if task.action_mode == ACTION_PATTERN:
            for k, row in enumerate(task.target):
                if (outs[k] > 0.5) == (row[t] > 0.5):
                    matches += 1
                    reward += 1.0
        elif task.action_mode == ACTION_PI_BITS:
            if (outs[0] > 0.5) != (task.target[0][t] > 0.5):
                rows.append((list(state), obs, act, reward))
                return Rollout(float(matches), t + 1, STATUS_FAILED, rows)
            matches += 1
            reward = 1.0
        elif task.action_mode == ACTION_PI_SERIES:
            series.append(list(outs[:len(ctrl.beh)]))
        else:
            act = action(task.action_mode, outs, magnitude)
            state = system.step(state, act)
        steps = t + 1
        if not all(math.isfinite(v) for v in state):
            status = STATUS_NAN
        elif task.plant == PLANT_CARTPOLE:
            if system.failed(state):
                status = STATUS_FAILED
                steps = t
            else:
                reward = 1.0
                if task.damping and len(swings) < 1000:
                    swings.append(abs(state[0]) + abs(state[1]) + abs(state[2]) + abs(state[3]))
        elif task.handstand is not None:
            tolerance, needed = task.handstand
            links = (state[0], state[0] + state[1])      # absolute angles of the two links
            up = all(abs(math.remainder(a - math.pi, 2 * math.pi)) <= tolerance for a in links)
            hold = hold + 1 if up else 0
            longest = max(longest, hold)
            highest = max(highest, -(math.cos(state[0]) + math.cos(state[0] + state[1])))
            reward = 1.0 if up else 0.0
            if hold >= needed:
                status = STATUS_GOAL
        elif task.plant in (PLANT_ACROBOT, PLANT_MOUNTAIN_CAR):
            if system.goal(state):
                status = STATUS_GOAL
            else:
                reward = -1.0
        rows.append((list(state), obs, act, reward))
        if status != STATUS_TIMEOUT:
            break
    if status == STATUS_NAN:
        return Rollout(-math.inf, steps, status, rows)
    if task.plant == PLANT_CARTPOLE and task.damping:
        # Gruau et al. (1996): 0.1 t/1000 + 0.9 * 0.75 / (sum over the last 100 balanced steps), capped at 1e5,
        # plus 1e6 when every step was balanced
        f = 0.1 * len(swings) / 1000
        if len(swings) >= 100:
            f += 0.9 * (0.75 / sum(swings[-100:]))
        f = min(f, 1e5) + (1e6 if status == STATUS_TIMEOUT else 0.0)
        return Rollout(f, steps, status, rows)
    if task.plant == PLANT_CARTPOLE:
        return Rollout(float(steps), steps, status, rows)
    if task.handstand is not None:
        f = 1e6 - steps if status == STATUS_GOAL else longest + (highest + 2.0) / 8.0
        return Rollout(f, steps, status, rows)
    if task.action_mode == ACTION_PI_SERIES:
        return Rollout(-pi_series_error(series), steps, status, rows)
    if task.plant in (PLANT_PATTERN, PLANT_PI):
        total = sum(len(r) for r in task.target)
        return Rollout(float(matches), steps, STATUS_GOAL if matches == total else status, rows)
    return Rollout(-float(steps - 1) if status == STATUS_GOAL else -float(steps), steps, status, rows)
