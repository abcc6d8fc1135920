"""Result plots of SMC experiments: success rates, convergence durations, horizons.

Each function takes plain data (dicts, or any objects with the same attribute
names, such as the SMC store's run records and summaries) and writes one figure:

* :func:`plot_success_rates` — per row, the measured success rate with its exact
  (Clopper-Pearson) interval as error bars, beside the paper's value.
* :func:`plot_success_panels` — success rates with their intervals as series over a
  category axis, one panel per group (the tables beyond the paper: no paper values);
  :func:`success_panels_figure` builds the same figure without writing it.
* :func:`plot_durations` — per label, the distribution of the convergence
  durations of the won runs (box, points, mean; the paper's mean when given).
* :func:`plot_horizons` — the horizon AMPC used at each step of one game, with its
  mean, and ``J`` on a log axis when given.

Rates are fractions in ``[0, 1]`` everywhere (the axes show percent). Figures are
built with matplotlib's object API (no pyplot, no window), so they work headless;
the format follows the suffix of ``path`` (``.png``, ``.pdf``, ``.svg``, ...).
matplotlib comes with ``pip install "vformation[render]"``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled

from vformation.smc import rate_percent

__all__ = [
    "plot_durations",
    "plot_horizons",
    "plot_success_panels",
    "plot_success_rates",
    "success_panels_figure",
]

_MISSING = object()
_OURS = "#1f77b4"
_PAPER = "#b0b0b0"
_SERIES = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#e377c2")


def _figure(width: float, height: float):
    try:
        from matplotlib.figure import Figure
    except ImportError as err:
        raise DependencyNotInstalled(
            'plotting needs matplotlib: run `pip install "vformation[render]"` '
            "(or `pip install matplotlib`)"
        ) from err
    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def _get(obj: Any, name: str, default: Any = _MISSING) -> Any:
    if isinstance(obj, Mapping):
        value = obj.get(name, default)
    else:
        value = getattr(obj, name, default)
    return value


def _save(fig: Any, path: str | os.PathLike[str]) -> Path:
    out = Path(path)
    if not out.suffix:
        raise ValueError(f"path needs a file suffix such as .png, got {str(path)!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def _fraction(value: Any, where: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{where} must be a fraction in [0, 1], got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a fraction in [0, 1], got {value!r}") from None
    if not 0.0 <= x <= 1.0:  # also rejects NaN
        hint = " (give fractions, not percent)" if 1.0 < x <= 100.0 else ""
        raise ValueError(f"{where} must be a fraction in [0, 1], got {value!r}{hint}")
    return x


def _row_values(row: Any, k: int) -> dict[str, Any]:
    label = _get(row, "label")
    if label is _MISSING or label is None:
        raise ValueError(f"rows[{k}] has no 'label'")
    where = f"rows[{k}] ({label})"
    rate = _get(row, "success_rate")
    if rate is _MISSING:
        raise ValueError(f"{where} has no 'success_rate'")
    rate = _fraction(rate, f"{where}.success_rate")
    lo, hi = _get(row, "ci_low"), _get(row, "ci_high")
    if lo is _MISSING or hi is _MISSING:
        interval = _get(row, "clopper_pearson")
        if interval is _MISSING:
            raise ValueError(f"{where} needs 'ci_low' and 'ci_high' (or 'clopper_pearson')")
        lo, hi = interval
    lo = _fraction(lo, f"{where}.ci_low")
    hi = _fraction(hi, f"{where}.ci_high")
    if not lo <= rate <= hi:
        raise ValueError(
            f"{where}: need ci_low <= success_rate <= ci_high, got {lo} <= {rate} <= {hi}"
        )
    paper = _get(row, "paper_success", None)
    paper = None if paper is None else _fraction(paper, f"{where}.paper_success")
    runs = _get(row, "runs", None)
    return {"label": str(label), "rate": rate, "lo": lo, "hi": hi, "paper": paper, "runs": runs}


def plot_success_rates(
    rows: Iterable[Mapping[str, Any] | Any],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
    interval_name: str = "95% Clopper-Pearson",
) -> Path:
    """Bar chart of success rates with their intervals, beside the paper's values.

    Parameters
    ----------
    rows : iterable of dicts (or objects with these attributes)
        ``label`` (str), ``success_rate``, ``ci_low``, ``ci_high`` (fractions in
        ``[0, 1]``; a ``clopper_pearson`` pair may stand for the last two),
        ``paper_success`` (fraction, or None / absent when the paper has none) and
        optionally ``runs`` (shown under the label).
    path : str or PathLike
        Output file; its suffix picks the format. Parent folders are created.
    title : str, optional
    interval_name : str, default "95% Clopper-Pearson"
        Legend text of the error bars.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        No rows, a missing field, a value outside ``[0, 1]`` or an interval that does
        not contain its rate.
    """
    data = [_row_values(row, k) for k, row in enumerate(rows)]
    if not data:
        raise ValueError("rows is empty: nothing to plot")
    n = len(data)
    fig = _figure(max(5.0, 1.0 + 0.9 * n), 4.2)
    ax = fig.add_subplot()
    x = np.arange(n, dtype=float)
    has_paper = any(d["paper"] is not None for d in data)
    width = 0.38 if has_paper else 0.6
    ours_x = x - width / 2 if has_paper else x
    rate = np.array([d["rate"] for d in data]) * 100
    err = np.array([[d["rate"] - d["lo"], d["hi"] - d["rate"]] for d in data]).T * 100
    ax.bar(ours_x, rate, width, color=_OURS, label="this suite", zorder=2)
    ax.errorbar(
        ours_x,
        rate,
        yerr=err,
        fmt="none",
        ecolor="black",
        capsize=4,
        lw=1.2,
        zorder=3,
        label=interval_name,
    )
    for xi, d in zip(ours_x, data, strict=True):
        text = rate_percent(d["rate"])
        ax.text(xi, d["hi"] * 100 + 1.5, text, ha="center", va="bottom", fontsize=8)
    if has_paper:
        px = [xi + width / 2 for xi, d in zip(x, data, strict=True) if d["paper"] is not None]
        pv = [d["paper"] * 100 for d in data if d["paper"] is not None]
        ax.bar(
            px, pv, width, color=_PAPER, hatch="//", edgecolor="#707070", label="paper", zorder=2
        )
        for xi, v in zip(px, pv, strict=True):
            ax.text(xi, v + 1.5, f"{v:.1f}", ha="center", va="bottom", fontsize=8, color="#505050")
    labels = [d["label"] if d["runs"] is None else f"{d['label']}\nn={d['runs']}" for d in data]
    long = max(len(d["label"]) for d in data) > 10
    ax.set_xticks(
        x, labels, rotation=30 if long else 0, ha="right" if long else "center", fontsize=9
    )
    ax.set_ylim(0, 112)
    ax.set_yticks(np.arange(0, 101, 20))
    ax.set_ylabel("controller success rate (%)")
    ax.grid(axis="y", alpha=0.3, zorder=0)
    fig.legend(loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    if title:
        ax.set_title(title)
    return _save(fig, path)


def _point_values(point: Any, k: int) -> dict[str, Any]:
    """A point of :func:`success_panels_figure`; ``rate`` None when it was not run."""
    out = {}
    for name in ("panel", "series", "x"):
        value = _get(point, name)
        if value is _MISSING or value is None:
            raise ValueError(f"points[{k}] has no {name!r}")
        out[name] = str(value)
    runs = _get(point, "runs", None)
    rate = _get(point, "success_rate", None)
    if rate is None or runs == 0:
        return {**out, "rate": None, "lo": None, "hi": None, "runs": 0}
    label = _get(point, "label", None) or f"{out['panel']} {out['series']} {out['x']}"
    values = _row_values({**_as_dict(point), "label": label}, k)
    return {**out, "rate": values["rate"], "lo": values["lo"], "hi": values["hi"], "runs": runs}


def _as_dict(obj: Any) -> dict[str, Any]:
    if isinstance(obj, Mapping):
        return dict(obj)
    names = ("success_rate", "ci_low", "ci_high", "clopper_pearson", "runs", "label")
    return {n: getattr(obj, n) for n in names if hasattr(obj, n)}


def _first_seen(values: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(values))


def success_panels_figure(
    points: Iterable[Mapping[str, Any] | Any],
    *,
    title: str | None = None,
    interval_name: str = "95% Clopper-Pearson",
    x_label: str | None = None,
) -> Any:
    """The figure of :func:`plot_success_panels`, not written (a matplotlib ``Figure``).

    Each panel is one axes (titled with its ``panel``, in the order the points first
    name them); in it, each series is one ``errorbar`` (its label the series name, the
    same colour in every panel) over the panel's categories ``x``. A point that was not
    run is no marker but the text "not run" at its category.
    """
    data = [_point_values(p, k) for k, p in enumerate(points)]
    if not data:
        raise ValueError("points is empty: nothing to plot")
    seen: set[tuple[str, str, str]] = set()
    for d in data:
        key = (d["panel"], d["series"], d["x"])
        if key in seen:
            raise ValueError(f"points has two entries for panel, series, x = {key}")
        seen.add(key)
    panels = _first_seen(d["panel"] for d in data)
    series = _first_seen(d["series"] for d in data)
    colours = {s: _SERIES[i % len(_SERIES)] for i, s in enumerate(series)}
    cats = {p: _first_seen(d["x"] for d in data if d["panel"] == p) for p in panels}
    widths = [max(1.6, len(cats[p])) for p in panels]
    per_category = max(1.05, 0.4 * len(series))  # inches: room for every series' label
    fig = _figure(max(5.0, 1.2 + per_category * sum(widths)), 4.4)
    axes = fig.subplots(1, len(panels), sharey=True, width_ratios=widths, squeeze=False)[0]
    step = 0.72 / max(1, len(series))
    for ax, panel in zip(axes, panels, strict=True):
        xs = {c: i for i, c in enumerate(cats[panel])}
        in_panel = [
            s for s in series if any(d["panel"] == panel and d["series"] == s for d in data)
        ]
        for j, s in enumerate(in_panel):
            offset = (j - (len(in_panel) - 1) / 2) * step
            pts = [d for d in data if d["panel"] == panel and d["series"] == s]
            run = [d for d in pts if d["rate"] is not None]
            if run:
                x = np.array([xs[d["x"]] for d in run], dtype=float) + offset
                y = np.array([d["rate"] for d in run]) * 100
                err = np.array([[d["rate"] - d["lo"], d["hi"] - d["rate"]] for d in run]).T * 100
                ax.errorbar(x, y, yerr=err, fmt="o", color=colours[s], ms=5, capsize=4,
                            label=s, zorder=3)  # fmt: skip
                # joined only between neighbouring categories: a gap where one was not run
                joined = np.full(len(cats[panel]), np.nan)
                joined[[xs[d["x"]] for d in run]] = y
                ax.plot(np.arange(len(joined)) + offset, joined, color=colours[s], lw=1.2,
                        zorder=2)  # fmt: skip
                for xi, d in zip(x, run, strict=True):
                    # neighbouring series' labels alternate in height so they do not overlap
                    y_text = d["hi"] * 100 + 1.5 + 7.0 * (j % 2)
                    ax.text(xi, y_text, f"{rate_percent(d['rate'])}%\nn={d['runs']}",
                            ha="center", va="bottom", fontsize=7, color=colours[s])  # fmt: skip
            for d in pts:
                if d["rate"] is None:
                    ax.text(xs[d["x"]] + offset, 2, "not run", rotation=90, ha="center",
                            va="bottom", fontsize=7, color=colours[s], alpha=0.65)  # fmt: skip
        ax.set_xticks(range(len(cats[panel])), cats[panel], fontsize=9)
        ax.set_xlim(-0.6, len(cats[panel]) - 0.4)
        ax.set_title(panel, fontsize=10)
        ax.grid(axis="y", alpha=0.3, zorder=0)
        if x_label:
            ax.set_xlabel(x_label)
    axes[0].set_ylim(0, 124)
    axes[0].set_yticks(np.arange(0, 101, 20))
    axes[0].set_ylabel("controller success rate (%)")
    from matplotlib.lines import Line2D

    # every series in the legend, also one drawn only as "not run"
    handles = [Line2D([], [], color=colours[s], marker="o", lw=1.2) for s in series]
    fig.legend(handles, series, loc="outside lower center", ncol=len(series), fontsize=8,
               frameon=False, title=f"error bars: {interval_name}", title_fontsize=8)  # fmt: skip
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def plot_success_panels(
    points: Iterable[Mapping[str, Any] | Any],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
    interval_name: str = "95% Clopper-Pearson",
    x_label: str | None = None,
) -> Path:
    """Success rates with their intervals as series over categories, in panels.

    For tables without paper values (``vformation plot success --table table4``): e.g.
    one panel per game, the attackers as series, ``M`` as the categories.

    Parameters
    ----------
    points : iterable of dicts (or objects with these attributes)
        ``panel``, ``series``, ``x`` (str: where the point goes), ``success_rate``,
        ``ci_low``, ``ci_high`` (fractions in ``[0, 1]``; or a ``clopper_pearson``
        pair), ``runs`` and optionally ``label``. A point with ``runs == 0`` or
        ``success_rate`` None is drawn as "not run" (never as 0 %).
    path : str or PathLike
        Output file; its suffix picks the format. Parent folders are created.
    title : str, optional
    interval_name : str, default "95% Clopper-Pearson"
    x_label : str, optional
        The label of every panel's category axis.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        No points, a missing field, two points at one place, a value outside
        ``[0, 1]`` or an interval that does not contain its rate.
    """
    fig = success_panels_figure(points, title=title, interval_name=interval_name, x_label=x_label)
    return _save(fig, path)


def _durations(items: Iterable[Any], label: str) -> tuple[list[float], int]:
    """The durations of the won runs among ``items`` and the number of runs."""
    won: list[float] = []
    total = 0
    for k, item in enumerate(items):
        total += 1
        if item is None:
            continue
        if isinstance(item, int | float | np.integer | np.floating) and not isinstance(item, bool):
            value: Any = item
        else:
            if not _get(item, "won", True):
                continue
            value = _get(item, "duration")
            if value is _MISSING:
                value = _get(item, "convergence_step")
            if value is _MISSING:
                raise ValueError(
                    f"records_by_label[{label!r}][{k}] has no 'duration' (or "
                    "'convergence_step'); give records or plain numbers"
                )
        if value is None:
            continue
        x = float(value)
        if not math.isfinite(x) or x < 0:
            raise ValueError(
                f"records_by_label[{label!r}][{k}]: a duration must be a finite number >= 0, "
                f"got {value!r}"
            )
        won.append(x)
    return won, total


def plot_durations(
    records_by_label: Mapping[str, Iterable[Any]],
    path: str | os.PathLike[str],
    *,
    paper_means: Mapping[str, float] | None = None,
    title: str | None = None,
    max_points: int = 400,
) -> Path:
    """Distribution of the convergence durations of the won runs, per label.

    Parameters
    ----------
    records_by_label : mapping of label -> iterable
        Each item a run record (a dict or an object with ``duration`` (or
        ``convergence_step``) and optionally ``won``), a plain duration, or None for
        a lost run. Lost runs count in ``n`` but have no duration.
    path : str or PathLike
    paper_means : mapping of label -> float, optional
        The paper's mean duration, drawn as a red cross.
    title : str, optional
    max_points : int, default 400
        At most this many jittered points per label (a random subset, fixed seed).

    Returns
    -------
    Path
    """
    if not isinstance(records_by_label, Mapping) or not records_by_label:
        raise ValueError("records_by_label must be a non-empty mapping of label -> records")
    labels = [str(k) for k in records_by_label]
    data = [_durations(v, str(k)) for k, v in records_by_label.items()]
    paper = dict(paper_means or {})
    unknown = set(paper) - set(labels)
    if unknown:
        raise ValueError(f"paper_means has labels not in records_by_label: {sorted(unknown)}")
    n = len(labels)
    fig = _figure(max(5.0, 1.2 + 0.9 * n), 4.2)
    ax = fig.add_subplot()
    rng = np.random.default_rng(0)
    x = np.arange(1, n + 1)
    boxes = [d for d, _ in data]
    present = [i for i, d in enumerate(boxes) if d]
    if present:
        ax.boxplot(
            [boxes[i] for i in present],
            positions=x[present],
            widths=0.5,
            whis=(5, 95),
            showfliers=False,
            patch_artist=True,
            boxprops={"facecolor": "#cfe0f1", "edgecolor": _OURS},
            medianprops={"color": _OURS, "lw": 1.5},
            whiskerprops={"color": _OURS},
            capprops={"color": _OURS},
            zorder=2,
        )
    for i, (d, _) in enumerate(data):
        if not d:
            ax.text(x[i], 0.5, "no wins", ha="center", va="bottom", fontsize=8, color="#707070")
            continue
        pts = np.asarray(d)
        if len(pts) > max_points:
            pts = rng.choice(pts, max_points, replace=False)
        jitter = rng.uniform(-0.18, 0.18, len(pts))
        ax.scatter(x[i] + jitter, pts, s=6, color=_OURS, alpha=0.35, lw=0, zorder=3)
        ax.scatter(
            [x[i]],
            [np.mean(d)],
            marker="D",
            s=30,
            color="black",
            zorder=4,
            label="mean" if i == present[0] else None,
        )
    first_paper = True
    for i, label in enumerate(labels):
        if label in paper:
            ax.scatter(
                [x[i]],
                [float(paper[label])],
                marker="x",
                s=50,
                color="#d62728",
                zorder=5,
                label="paper mean" if first_paper else None,
            )
            first_paper = False
    ticks = [f"{lab}\n{len(d)}/{tot} won" for lab, (d, tot) in zip(labels, data, strict=True)]
    ax.set_xticks(x, ticks, fontsize=9)
    ax.set_xlim(0.4, n + 0.6)
    ax.set_ylim(bottom=0)
    ax.set_ylabel("convergence duration (steps)")
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.grid(axis="y", alpha=0.3, zorder=0)
    if present or paper:
        ax.legend(loc="upper right", fontsize=8)
    if title:
        ax.set_title(title)
    return _save(fig, path)


def plot_horizons(
    horizons_per_step: Sequence[int],
    path: str | os.PathLike[str],
    *,
    J: Sequence[float] | None = None,
    phi: float | None = None,
    h_max: int | None = None,
    title: str | None = None,
) -> Path:
    """The horizon AMPC used at each step of one game.

    Parameters
    ----------
    horizons_per_step : sequence of int
        Horizon of applied step ``1, 2, ...`` (each ``>= 1``), e.g. a game record's
        ``horizons``.
    path : str or PathLike
    J : sequence of float, optional
        ``J`` at ``t = 0 .. n`` (``n + 1`` values) or at ``t = 1 .. n``; drawn on a
        log axis on the right.
    phi : float, optional
        The V-formation threshold, drawn as a line on the ``J`` axis.
    h_max : int, optional
        The largest horizon allowed, drawn as a line.
    title : str, optional

    Returns
    -------
    Path
    """
    try:
        h = np.asarray(list(horizons_per_step))
    except TypeError:
        raise ValueError("horizons_per_step must be a sequence of ints") from None
    if h.ndim != 1 or h.size == 0:
        raise ValueError(f"horizons_per_step must be a non-empty 1-d sequence, got shape {h.shape}")
    integral = np.issubdtype(h.dtype, np.integer) or (
        np.issubdtype(h.dtype, np.floating) and bool(np.all(h == np.round(h)))
    )
    if not integral:
        raise ValueError("horizons_per_step must hold integers")
    if np.any(h < 1):
        raise ValueError(f"horizons_per_step must be >= 1, got min {h.min()}")
    h = h.astype(int)
    n = h.size
    steps = np.arange(1, n + 1)
    fig = _figure(max(5.5, min(12.0, 3.0 + 0.15 * n)), 3.8)
    ax = fig.add_subplot()
    ax.bar(steps, h, width=0.8, color=_OURS, alpha=0.85, label="horizon h", zorder=2)
    mean = float(h.mean())
    ax.axhline(mean, color="black", ls="--", lw=1, label=f"mean {mean:.2f}", zorder=3)
    top = max(int(h.max()), h_max or 0)
    if h_max is not None:
        ax.axhline(h_max, color="#707070", ls=":", lw=1, label=f"h_max {h_max}", zorder=3)
    ax.set_ylim(0, top + 0.8)
    ax.set_yticks(range(0, top + 1))
    ax.set_xlim(0.4, n + 0.6)
    ax.set_xlabel("step")
    ax.set_ylabel("horizon")
    ax.grid(axis="y", alpha=0.3, zorder=0)
    handles, names = ax.get_legend_handles_labels()
    if J is not None:
        j = np.asarray(list(J), dtype=float)
        if j.ndim != 1 or j.size not in (n, n + 1):
            raise ValueError(f"J must have {n + 1} (t = 0..n) or {n} values, got {j.size}")
        t = np.arange(n + 1 - j.size, n + 1)
        ax2 = ax.twinx()
        pos_j = np.where(j > 0, j, np.nan)
        (line,) = ax2.plot(t, pos_j, color="#d62728", marker="o", ms=3, lw=1.4, label="J")
        handles.append(line)
        names.append("J")
        if phi is not None:
            ref = ax2.axhline(phi, color="#d62728", ls=":", lw=1, label=f"phi {phi:g}")
            handles.append(ref)
            names.append(f"phi {phi:g}")
        ax2.set_yscale("log")
        ax2.set_ylabel("J (log)", color="#d62728")
        ax2.tick_params(axis="y", colors="#d62728")
        ax.set_xlim(-0.6 if j.size == n + 1 else 0.4, n + 0.6)
    fig.legend(
        handles, names, loc="outside lower center", ncol=len(names), fontsize=8, frameon=False
    )
    if title:
        ax.set_title(title)
    return _save(fig, path)
