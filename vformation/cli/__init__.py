"""The ``vformation`` command: play one game, run an SMC experiment, reproduce the paper.

Subcommands (``vformation COMMAND --help`` for each, with examples)::

    vformation play       one game, step by step (J and its parts, the horizon)
    vformation smc        N i.i.d. games of one experiment, resumable, with intervals
    vformation reproduce  the paper's Tables 1-3 beside the paper's numbers, and Tables 4-5
    vformation render     one game drawn: PNG frames (--out DIR) and/or a GIF/MP4 (--save)
    vformation plot       figures from the SMC store: success, durations, horizons
    vformation train      Stable-Baselines3 training (added by the ``train`` package)
    vformation warmup     compile the numba kernels now (else the first command does)

The package: one module per command (:mod:`~vformation.cli.play`,
:mod:`~vformation.cli.smc`, :mod:`~vformation.cli.reproduce`,
:mod:`~vformation.cli.render`, :mod:`~vformation.cli.plot`; ``warmup`` is
:mod:`vformation.warmup`), :mod:`~vformation.cli.flags` (the option groups, each flag
defined once, and :func:`experiment_from_args`), :mod:`~vformation.cli.common` (argument
types, checks, output helpers, the store) and :mod:`~vformation.cli.app` (the parser and
:func:`main`, which turns errors into exit statuses).

Adding a subcommand: write ``add_NAME_command(subparsers)`` in your own module — it
calls ``subparsers.add_parser(...)`` and sets ``handler=`` (a function ``args -> int``
exit status) with ``parser.set_defaults`` — and append it to :data:`COMMANDS`, or,
from another package, declare it in the entry-point group ``vformation.commands``
(:func:`plugin_commands`; how ``train`` adds ``vformation train``). The
shared option groups (:func:`add_game_arguments`, :func:`add_player_arguments`,
:func:`add_run_arguments`) and :func:`experiment_from_args` are public for that.

JSON output (``--json``; rates are fractions in ``[0, 1]``, a missing mean is ``null``):

* ``play``: ``label``, ``experiment`` (the config), ``seed``, ``index``, ``phi``,
  ``counted_from``, the run record (``won``, ``duration``, ``mean_horizon``, ``steps``,
  ``collisions``, ``final_J``, ``wall_time``, ``extra``) and ``trajectory``: one
  ``{t, J, vm, cv, ub, horizon, collisions, displaced}`` per state ``t = 0 .. steps``
  (``displaced``: the birds, numbered from 1, displaced in the step that reached it).
* ``smc``: the summary (``label``, ``runs``, ``wins``, ``success_rate``, ``delta``,
  ``hoeffding_half_width``, ``alpha``, ``clopper_pearson``, ``ci_low``, ``ci_high``,
  ``mean_duration``, ``mean_horizon``, ``mean_wall_time``, ``collisions``,
  ``config_id``, ``sprt_decision``) and ``n_runs``, ``n_runs_from``, ``master_seed``,
  ``new_games``, ``elapsed``, ``games_per_second``, ``db`` (the store new games went
  to), ``db_sources`` (read-only stores also read), ``experiment``, ``sprt`` (``null``,
  or ``{theta, indiff, p0, p1, alpha, beta, decision}``; ``p0``, ``p1``: the indifference
  region, :func:`vformation.smc.stats.indifference_region`).
* ``reproduce``: ``{"table", "title", "runs", "master_seed", "db", "db_sources", "alpha",
  "delta", "paper_runs", "verdict_rule", "rows": [...], "unavailable": [...]}``, each row
  ``{label, runs, wins, success_rate, ci_low, ci_high, hoeffding_half_width,
  mean_duration, mean_horizon, collisions, mean_wall_time, paper: {success,
  success_percent, duration, horizon}, paper_success, paper_interval, paper_in_ci,
  ours_in_paper_interval, verdict, statistics, config_id, experiment}``
  (see :class:`vformation.experiments.RowResult`). In Tables 4 and 5 (no paper numbers)
  the ``paper*`` and ``verdict`` entries are ``null``, ``statistics`` holds the row's
  per-game medians (e.g. ``median_energy``), and ``unavailable`` lists ``[label,
  reason]`` of the rows this version cannot play yet; ``reproduce table5 --search``
  adds a ``search`` entry.
* ``render``: ``label``, ``experiment``, ``seed``, ``index``, the run record, ``frames``
  (states drawn, ``steps + 1``), ``size`` (``[width, height]``), ``out``, ``files`` (the
  PNGs written) and ``saved`` (the animation, or ``null``).
* ``plot``: ``plot`` (the kind) and ``out`` (the figure); ``success``: ``rows`` of
  ``{label, runs, wins, success_rate, ci_low, ci_high, paper_success, config_id}``;
  ``durations``: ``rows`` of ``{label, runs, wins, mean_duration, paper_duration,
  config_id}``; ``horizons``: ``game``, ``horizons`` (one per step shown),
  ``mean_horizon``, ``stopped_steps`` (trailing steps of horizon 0 left out) and ``J``
  (``t = 0 ..``, or ``null`` for a stored game).

Exit status: 0 on success; 2 for bad input (a one-line message, no traceback; ``--debug``
shows it; a store that cannot be used, e.g. a full disk or a read-only file, is reported
so too); 1 when something the command needs is missing (Pillow, Ray) or worker processes
kept dying; 130 when interrupted by Ctrl-C, 143 by SIGTERM (the games finished so far are
kept in the store, and the same command resumes).

Store (``--db``): without it, new games go to the user store (``$VFORMATION_DB``, else
``$XDG_DATA_HOME/vformation/vformation.sqlite``, else
``~/.local/share/vformation/vformation.sqlite``), and the games committed in the
checkout's ``results/vformation.sqlite`` are read too, read-only, so ``reproduce`` shows
them at once; ``--db PATH`` uses that file alone.
"""

from .app import COMMAND_ENTRY_POINTS, COMMANDS, build_parser, main, plugin_commands
from .flags import (
    add_game_arguments,
    add_player_arguments,
    add_run_arguments,
    experiment_from_args,
)

__all__ = [
    "COMMANDS",
    "COMMAND_ENTRY_POINTS",
    "add_game_arguments",
    "add_player_arguments",
    "add_run_arguments",
    "build_parser",
    "experiment_from_args",
    "main",
    "plugin_commands",
]
