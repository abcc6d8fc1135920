"""The one engine of the games: ``K`` flocks of one game, stepped by one compiled call.

Every consumer steps games through it: the Python :class:`~vformation_env.games.Game`
(so :func:`~vformation_env.match.play_match`, SMC and the CLI) and the Gymnasium,
PettingZoo and vector environments.

=================  ====================================================================
module             job
=================  ====================================================================
``layout``         the names of the packed arrays' fields, the outcome codes
``start_states``   compiled start-state samplers (:func:`draw_start_states`)
``kernel``         the compiled step, one function per part of the rule
``batch``          :class:`FlockBatch`: the state of ``K`` games and its accessors
``options``        :class:`EnvOptions` and :func:`build_game` (an env's keyword split)
=================  ====================================================================

The rules themselves live in the model's modules, once each: the transition
(:mod:`vformation_env.dynamics`), the collision rule (:mod:`vformation_env.collisions`),
the attacker's budget (:mod:`vformation_env.attack_budget`), the action decoding
(:mod:`vformation_env.spaces`) and ``J`` (:mod:`vformation_env.fitness`).
"""

from vformation_env.engine.batch import FIRST, FlockBatch, child_seed
from vformation_env.engine.layout import LOST, OUTCOMES, RUNNING, STALLED, WON
from vformation_env.engine.options import EnvOptions, as_action, build_game
from vformation_env.engine.start_states import draw_start_states

__all__ = [
    "EnvOptions",
    "FIRST",
    "FlockBatch",
    "LOST",
    "OUTCOMES",
    "RUNNING",
    "STALLED",
    "WON",
    "as_action",
    "build_game",
    "child_seed",
    "draw_start_states",
]
