"""Named fields of the engine's packed arrays, and the outcome codes.

The compiled step reads and writes a few packed arrays (fewer arguments to dispatch);
every index into them is one of these names, in the kernels and in the environments
alike (numba reads a module's integer constants as compile-time constants).

=================  ========  ==========================================================
array              shape     fields
=================  ========  ==========================================================
``ints``           (K, 8)    :data:`STEP` ``t``, :data:`OUTCOME` (an outcome code),
                             :data:`CONVERGENCE` (the win's step in the counted window,
                             -1 until won), :data:`TOTAL_COLLISIONS`,
                             :data:`COLLISIONS` (of the last step), :data:`TERMINATED`,
                             :data:`TRUNCATED` (flags of the last step),
                             :data:`OUT_OF_V` (counted steps with ``J >= phi`` so far)
``floats``         (K, 11)   :data:`J`, :data:`VM`, :data:`CV`, :data:`UB` (the current
                             state's fitness), :data:`REWARD` (controller, last step),
                             :data:`FRAME_COS`, :data:`FRAME_SIN` (the relative view's
                             heading), :data:`ENERGY` (``UB - 1`` summed over the
                             counted steps so far), :data:`HEADING0`,
                             :data:`DHEADING` (heading rule: the heading at ``t = 0``
                             and the current one's deviation from it, degrees),
                             :data:`MINDIST` (collision rule: the current state's
                             smallest pair distance)
``fpar``           (14,)     the game's real constants: :data:`RHO` ... :data:`D_DANGER`
``ipar``           (14,)     the game's timing, the sides' action modes, the outcome
                             rule and the attack channel: :data:`N_DISPLACED` ...
                             :data:`ADVERSARY`
=================  ========  ==========================================================

Outcome rules (``ipar[OUTCOME_RULE]``): :data:`RULE_REACH`, the paper's (won at the
first counted step with ``J < phi``), or :data:`RULE_BUDGET`, the energy game's
(``docs/games.md``): decided at the step budget, won iff at most ``MAX_OUT_OF_V``
counted steps had ``J >= phi`` and the counted ``sum(UB - 1)`` is at most
``MAX_ENERGY``; or :data:`RULE_HEADING`, the heading game's (``docs/games.md``): the
reach rule, but lost (terminated) at the first step with ``|dheading| > MAX_DHEADING``.
:data:`OUT_OF_V` and :data:`ENERGY` are kept by the budget rule only, :data:`HEADING0`
and :data:`DHEADING` by the heading rule only (zero under the others).
:data:`RULE_COLLISION`, the collision game's: the reach rule, but lost (terminated) at
the first state with two birds closer than ``D_DANGER``; its attack channel
(``ipar[CHANNEL]``) is :data:`CHANNEL_SPOOF` (the attacker's projected requests are
offsets of the positions the controller observes, not displacements) or
:data:`CHANNEL_BIRD` (the attacker's action for bird ``ADVERSARY`` is that bird's
acceleration, and ``J`` is the other birds'). Every other game has
:data:`CHANNEL_NONE`.
"""

from __future__ import annotations

# ---------------------------------------------------------------- outcome codes
#: ``ints[k, OUTCOME]``: the game goes on.
RUNNING = 0
#: The controller reached ``J < phi`` at a counted step (budget rule: it kept within
#: both budgets up to the step budget).
WON = 1
#: The budget is spent without a win.
LOST = 2
#: A bird in the flock stopped dead (``J`` undefined): lost at once.
STALLED = 3
#: ``info["outcome"]`` by outcome code.
OUTCOMES = ("running", "controller", "attacker", "attacker")

# ---------------------------------------------------------------- ints[k, ...]
STEP = 0
OUTCOME = 1
CONVERGENCE = 2
TOTAL_COLLISIONS = 3
COLLISIONS = 4
TERMINATED = 5
TRUNCATED = 6
OUT_OF_V = 7  # budget rule: counted steps with J >= phi so far
N_INTS = 8

# ---------------------------------------------------------------- floats[k, ...]
J = 0
VM = 1
CV = 2
UB = 3
REWARD = 4
FRAME_COS = 5
FRAME_SIN = 6
ENERGY = 7  # budget rule: sum of UB - 1 over the counted steps so far
HEADING0 = 8  # heading rule: the flock's heading at t = 0, degrees in (-180, 180]
DHEADING = 9  # heading rule: the current heading minus HEADING0, wrapped, degrees
MINDIST = 10  # collision rule: the smallest pair distance of the current state
N_FLOATS = 11

# ---------------------------------------------------------------- fpar[...]
RHO = 0
V_MAX = 1  # <= 0: no speed cap
D_MIN = 2
W = 3
D0 = 4
LAM = 5
THETA = 6
BOUND_M = 7  # M, the largest displacement
PHI = 8
BONUS = 9
LOG_SCALE = 10  # the reward mode: LOG_J_SCALE for "log_j", 0 for "j"
MAX_ENERGY = 11  # budget rule: the largest counted sum(UB - 1) of a win
MAX_DHEADING = 12  # heading rule: the largest |dheading| of a game still running
D_DANGER = 13  # collision rule: a state with a pair closer than this is lost
N_FPAR = 14

# ---------------------------------------------------------------- ipar[...]
N_DISPLACED = 0  # R, birds displaced per attack step
ATTACK_WINDOW = 1
COUNTED_FROM = 2
MAX_STEPS = 3
CTRL_NORMALIZED = 4  # the controller's actions are normalized (an agent's)
CTRL_ROTATED = 5  # ... and in the relative view's heading frame
ATT_NORMALIZED = 6
ATT_ROTATED = 7
RELATIVE = 8  # compute the relative view after each step
HAS_DISP = 9  # this step has displacement requests
OUTCOME_RULE = 10  # RULE_REACH, RULE_BUDGET or RULE_HEADING
MAX_OUT_OF_V = 11  # budget rule: the most counted steps with J >= phi of a win
CHANNEL = 12  # CHANNEL_NONE, CHANNEL_SPOOF or CHANNEL_BIRD
ADVERSARY = 13  # bird channel: the index of the bird the attacker flies (-1 otherwise)
N_IPAR = 14

# ---------------------------------------------------------------- outcome rules
#: Won at the first counted step with ``J < phi`` (the paper's games).
RULE_REACH = 0
#: Decided at the step budget by the out-of-V and energy budgets (the energy game).
RULE_BUDGET = 1
#: The reach rule, lost at the first step off the heading bound (the heading game).
RULE_HEADING = 2
#: The reach rule, lost at the first state with a pair closer than ``D_DANGER`` (the
#: collision game).
RULE_COLLISION = 3
#: A kernel's internal verdict under the heading rule: off the bound (stored as LOST,
#: and the episode terminates).
OFF_HEADING = -1
#: A kernel's internal verdict under the collision rule: a pair closer than
#: ``D_DANGER`` (stored as LOST, and the episode terminates).
COLLIDED = -2

# ---------------------------------------------------------------- attack channels
#: The attacker's requests are displacements (every game but the collision game).
CHANNEL_NONE = 0
#: The collision game's spoofing: the requests offset what the controller observes.
CHANNEL_SPOOF = 1
#: The collision game's adversarial bird: the attacker flies bird ``ADVERSARY``.
CHANNEL_BIRD = 2

# the clock of a flock at its start (STEP .. TRUNCATED)
START_INTS = (0, RUNNING, -1, 0, 0, 0, 0, 0)
