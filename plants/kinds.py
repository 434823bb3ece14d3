"""Integer codes shared by the plant modules and the compiled rollout loop (plant codes travel in batches: a
code, once given, keeps its meaning)."""

PLANT_CARTPOLE = 0
PLANT_ACROBOT = 1
PLANT_MOUNTAIN_CAR = 2
PLANT_PATTERN = 3
PLANT_PI = 4            # the developmental pi tasks (§3.3)
PLANT_PENDULUM = 5      # Gymnasium's Pendulum-v1, compiled (not a thesis task)

ACTION_BANG_BANG = 0   # boolean output -> +F / -F
ACTION_REAL = 1        # real output clipped to [0, 1] -> [-F, +F] (§7.2)
ACTION_ARGMAX3 = 2     # argmax of three outputs -> [0, -1, +1] (ties to the first)
ACTION_PATTERN = 3     # outputs are compared with the target pattern
ACTION_PI_BITS = 4     # output 0 spells pi in binary until its first error (§3.3.2, experiment 1)
ACTION_PI_SERIES = 5   # the real outputs build the pi series of §3.3.2 (experiment 2)

STATUS_TIMEOUT = 0     # ran max_steps (for pole balancing: success)
STATUS_FAILED = 1      # the plant failed (pole fell, cart left the track)
STATUS_GOAL = 2        # goal reached (acrobot, mountain car, whole pattern matched)
STATUS_NAN = 3         # non-finite state: fitness -inf
STATUS_REFUSED = 4     # the worker could not evaluate the batch at all (its reason says why): fitness -inf
STATUS_ENV_ERROR = 5   # a Gymnasium environment raised: fitness -inf, the reason names the exception

STATUS_NAMES = {STATUS_TIMEOUT: "timeout", STATUS_FAILED: "failed", STATUS_GOAL: "goal",
                STATUS_NAN: "non-finite plant state", STATUS_REFUSED: "batch refused",
                STATUS_ENV_ERROR: "environment raised"}
