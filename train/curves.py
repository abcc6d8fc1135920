"""Learning curves of training runs: the evaluation win rate against the timesteps.

Every run of :func:`train.training.train` writes ``evaluations.json`` beside its model
(:class:`~train.callbacks.WinRateCallback`): one deterministic evaluation every
``eval_freq`` timesteps, each with its ``timesteps``, ``wins`` and ``episodes``.
:func:`load_curve` reads one run's; :func:`plot_curves` draws several runs on one axes,
each evaluation as its win rate with the exact (Clopper-Pearson) 95% interval as an
error bar, and the training episodes' running win rate (``train_win_rate``, sampling
the policy) as a dotted line where it was logged.

Command line::

    python -m train.curves results/rl/ppo_rbg_bird2_fast="RBG, bird 2" \\
        results/rl/ppo_rdg_M0.5_fast="RDG, M = 0.5" --out docs/img/rl_curves.png

matplotlib comes with ``pip install "vformation[render]"``.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from gymnasium.error import DependencyNotInstalled

from vformation.smc import clopper_pearson

__all__ = ["Curve", "load_curve", "main", "plot_curves"]

#: Name of the evaluation history beside a saved model.
EVALUATIONS_NAME = "evaluations.json"


@dataclass(frozen=True)
class Curve:
    """One run's evaluations, in the order they were made.

    Attributes
    ----------
    label : str
    timesteps : ndarray of int, shape ``(E,)``
        Timesteps learned at each evaluation.
    wins, episodes : ndarray of int, shape ``(E,)``
        The learner's wins in each evaluation, out of its episodes.
    train_win_rate : ndarray of float, shape ``(E,)``
        The running win rate of the training episodes at each evaluation (NaN where
        it was not logged).
    """

    label: str
    timesteps: np.ndarray
    wins: np.ndarray
    episodes: np.ndarray
    train_win_rate: np.ndarray

    @property
    def win_rate(self) -> np.ndarray:
        """``wins / episodes``, shape ``(E,)``."""
        return self.wins / self.episodes

    def interval(self, alpha: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
        """The Clopper-Pearson interval of each evaluation: ``(low, high)``, each ``(E,)``."""
        bounds = [
            clopper_pearson(int(k), int(n), alpha)
            for k, n in zip(self.wins, self.episodes, strict=True)
        ]
        low, high = np.array(bounds, dtype=float).reshape(-1, 2).T
        return low, high


def load_curve(path: str | os.PathLike[str], label: str | None = None) -> Curve:
    """The learning curve of one run.

    Parameters
    ----------
    path : path-like
        The run's output directory, or its ``evaluations.json``.
    label : str, optional
        Legend entry (default: the directory's name).

    Raises
    ------
    ValueError
        When the file is missing, holds no evaluation, or an evaluation lacks
        ``timesteps``, ``wins`` or ``episodes`` (or has ``episodes < 1``).
    """
    p = Path(path)
    if p.is_dir():
        p = p / EVALUATIONS_NAME
    if not p.is_file():
        raise ValueError(f"no {EVALUATIONS_NAME} at {str(path)!r}")
    data = json.loads(p.read_text(encoding="utf-8"))
    evaluations = data.get("evaluations") if isinstance(data, Mapping) else None
    if not evaluations:
        raise ValueError(f"{str(p)!r} holds no evaluation")
    rows = []
    for i, ev in enumerate(evaluations):
        try:
            steps, wins, episodes = int(ev["timesteps"]), int(ev["wins"]), int(ev["episodes"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(
                f"evaluation {i} of {str(p)!r} needs integer timesteps, wins and episodes"
            ) from None
        if episodes < 1 or not 0 <= wins <= episodes:
            raise ValueError(
                f"evaluation {i} of {str(p)!r}: wins must be in [0, episodes] and episodes "
                f">= 1, got {wins} of {episodes}"
            )
        train = ev.get("train_win_rate")
        rows.append((steps, wins, episodes, np.nan if train is None else float(train)))
    table = np.array(rows, dtype=float)
    return Curve(
        label=label if label is not None else p.parent.name,
        timesteps=table[:, 0].astype(np.int64),
        wins=table[:, 1].astype(np.int64),
        episodes=table[:, 2].astype(np.int64),
        train_win_rate=table[:, 3],
    )


def plot_curves(
    curves: Sequence[Curve],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
    target: Mapping[str, float] | None = None,
) -> Path:
    """Draw win rate against timesteps for each curve and save the figure.

    Parameters
    ----------
    curves : sequence of Curve
        At least one.
    path : path-like
        The figure (format from the suffix: ``.png``, ``.pdf``, ``.svg``).
    title : str, optional
    target : dict, optional
        Label -> a target win rate in ``[0, 1]``, drawn as a dashed line in the
        curve's colour.

    Returns
    -------
    Path
        ``path``.
    """
    if not curves:
        raise ValueError("curves must hold at least one Curve")
    out = Path(path)
    if not out.suffix:
        raise ValueError(f"path needs a file suffix such as .png, got {str(path)!r}")
    try:
        from matplotlib.figure import Figure
    except ImportError as err:
        raise DependencyNotInstalled(
            'plotting needs matplotlib: run `pip install "vformation[render]"`'
        ) from err
    fig = Figure(figsize=(7.0, 4.2), dpi=110, layout="constrained")
    ax = fig.add_subplot()
    for k, curve in enumerate(curves):
        color = f"C{k}"
        steps = curve.timesteps / 1e6
        rate = curve.win_rate
        low, high = curve.interval()
        ax.errorbar(
            steps,
            100 * rate,
            yerr=100 * np.vstack([rate - low, high - rate]),
            color=color,
            marker="o",
            markersize=4,
            capsize=2,
            label=f"{curve.label} (deterministic evaluation)",
        )
        if np.isfinite(curve.train_win_rate).any():
            ax.plot(
                steps,
                100 * curve.train_win_rate,
                color=color,
                linestyle=":",
                label=f"{curve.label} (training episodes)",
            )
        goal = (target or {}).get(curve.label)
        if goal is not None:
            if not 0.0 <= goal <= 1.0:
                raise ValueError(f"target of {curve.label!r} must be in [0, 1], got {goal!r}")
            ax.axhline(100 * goal, color=color, linestyle="--", linewidth=0.8)
    ax.set_xlabel("timesteps (millions)")
    ax.set_ylabel("win rate (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if title:
        ax.set_title(title)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def _run_label(arg: str) -> tuple[str, str | None]:
    path, sep, label = arg.partition("=")
    return path, (label if sep else None)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.curves RUN[=LABEL] ... --out FIGURE [--title T]``."""
    parser = argparse.ArgumentParser(
        prog="python -m train.curves",
        description="Plot evaluation win rate against timesteps of training runs.",
    )
    parser.add_argument(
        "runs", nargs="+", help="run directories (or evaluations.json), each optionally =LABEL"
    )
    parser.add_argument("--out", required=True, help="the figure, e.g. docs/img/rl_curves.png")
    parser.add_argument("--title", default=None)
    parser.add_argument(
        "--target",
        action="append",
        default=[],
        metavar="LABEL=RATE",
        help="a target win rate (fraction) drawn for the run of that label",
    )
    args = parser.parse_args(argv)
    curves = [load_curve(path, label) for path, label in map(_run_label, args.runs)]
    targets: dict[str, float] = {}
    for item in args.target:
        label, sep, rate = item.rpartition("=")
        if not sep:
            parser.error(f"--target must be LABEL=RATE, got {item!r}")
        try:
            targets[label] = float(rate)
        except ValueError:
            parser.error(f"--target rate must be a number, got {rate!r}")
    print(plot_curves(curves, args.out, title=args.title, target=targets))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
