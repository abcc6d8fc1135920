"""``vformation plot success --table table4|table5``: the figure's data from a tiny store
(a few games of the zero controller), not its pixels."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from vformation.__main__ import main  # noqa: E402
from vformation.experiments import run_experiment, table4, table5  # noqa: E402
from vformation.experiments.removal_search import SEARCH_FORMAT  # noqa: E402
from vformation.plots import success_panels_figure  # noqa: E402
from vformation.smc import RunOptions, Store  # noqa: E402

QUIET = RunOptions(workers=1, progress=False)


def _run(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


@pytest.fixture(scope="module")
def beyond_store(tmp_path_factory):
    """Two Table 4 rows and one Table 5 row, 3 games each, the zero controller."""
    root = tmp_path_factory.mktemp("beyond")
    search = root / "search.json"
    search.write_text(json.dumps({
        "format": SEARCH_FORMAT, "kind": "vformation removal search", "settings": {},
        "version": "test", "command": "", "results": {"B=7": {"R=1": {"removed": [4]}}},
    }))  # fmt: skip
    path = root / "store.sqlite"
    t4 = {r.label: r for r in table4().rows}
    with Store(path) as store:
        for label in ("Heading random M=0.25", "Heading random M=1.00"):
            exp = t4[label].experiment.with_controller("zero")
            run_experiment(exp, 3, 0, store, options=QUIET)
        exp = table5(search_file=search).rows[0].experiment.with_controller("zero")
        run_experiment(exp, 3, 0, store, options=QUIET)
    return path, search


def test_table4_panels_from_the_store(capsys, tmp_path, beyond_store):
    db, _ = beyond_store
    out = tmp_path / "t4.png"
    status, text, err = _run(
        capsys, "plot", "success", "--db", db, "--table", "table4", "--controller", "zero",
        "--out", out, "--json",
    )  # fmt: skip
    assert status == 0, err
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = {r["label"]: r for r in json.loads(text)["rows"]}
    assert len(rows) == len(table4().rows) + len(table4().unavailable)
    run = rows["Heading random M=0.25"]
    assert (run["panel"], run["series"], run["x"], run["runs"]) == (
        "Heading", "random attacker", "M=0.25", 3,
    )  # fmt: skip
    assert run["ci_low"] <= run["success_rate"] == run["wins"] / 3 <= run["ci_high"]
    missing = rows["Heading AMPC M=0.50"]
    assert missing["runs"] == 0 and missing["success_rate"] is None
    assert rows["Collision bird random"]["x"] == "(no M)"
    assert "left out" in err

    # the figure: one panel per game, M left to right, the stored rows as markers
    fig = success_panels_figure(list(rows.values()))
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[:2] == ["Energy", "Heading"]
    heading = fig.axes[1]
    assert [t.get_text() for t in heading.get_xticklabels()] == ["M=0.25", "M=0.5", "M=1"]
    (bars,) = heading.containers  # only the random attacker was run
    assert bars.get_label() == "random attacker"
    line = bars.lines[0]
    assert list(line.get_xdata().round(6)) == [-0.18, 1.82]  # M=0.25 and M=1, offset
    expected = [rows[f"Heading random M={m}"]["success_rate"] * 100 for m in ("0.25", "1.00")]
    assert list(line.get_ydata()) == pytest.approx(expected)
    # the line between the random attacker's points has a gap at the row not run
    (joined,) = [ln for ln in heading.lines if len(ln.get_ydata()) == 3]
    assert np.isnan(joined.get_ydata()[1]) and not np.isnan(joined.get_ydata()[0])
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [
        "random attacker", "AMPC attacker",
    ]  # fmt: skip
    # never drawn as 0 %: the energy panel has no marker, only "not run" texts
    assert not fig.axes[0].containers
    assert sum(t.get_text() == "not run" for t in fig.axes[0].texts) == 6


def test_table5_b_on_x_and_a_series_per_r(capsys, tmp_path, beyond_store):
    db, search = beyond_store
    out = tmp_path / "t5.svg"
    status, text, err = _run(
        capsys, "plot", "success", "--db", db, "--table", "table5", "--search-file", search,
        "--controller", "zero", "--out", out, "--json",
    )  # fmt: skip
    assert status == 0, err
    rows = json.loads(text)["rows"]
    assert len(rows) == 12  # 4 B x 3 R, 11 of them not searched
    (run,) = [r for r in rows if r["runs"]]
    assert (run["series"], run["x"], run["runs"]) == ("R=1", "7", 3)
    fig = success_panels_figure(rows)
    (ax,) = fig.axes
    assert [t.get_text() for t in ax.get_xticklabels()] == ["7", "9", "11", "15"]
    (bars,) = ax.containers
    assert bars.get_label() == "R=1"
    assert list(bars.lines[0].get_ydata()) == pytest.approx([run["success_rate"] * 100])


def test_beyond_plot_bad_input(capsys, tmp_path, beyond_store):
    db, search = beyond_store
    out = tmp_path / "x.png"
    # the table's own AMPC rows were never run: the rows of the same label stand in
    status, _, err = _run(capsys, "plot", "success", "--db", db, "--table", "table4",
                          "--out", out)  # fmt: skip
    assert status == 0 and "(same label)" in err
    # no search file: every table5 row is unavailable, nothing to draw
    status, _, err = _run(capsys, "plot", "success", "--db", db, "--table", "table5",
                          "--search-file", tmp_path / "none.json", "--out", out,
                          "--overwrite")  # fmt: skip
    assert status == 2 and "reproduce table5" in err
    status, _, err = _run(capsys, "plot", "success", "--db", db, "--table", "table4",
                          "--search-file", search, "--out", tmp_path / "y.png")  # fmt: skip
    assert status == 2 and "--search-file" in err
    status, text, err = _run(capsys, "plot", "success", "--db", db, "--table", "table4",
                             "--controller", "zero", "--row", "Heading random M=1.00",
                             "--out", tmp_path / "one.png", "--json")  # fmt: skip
    assert status == 0, err
    assert [r["label"] for r in json.loads(text)["rows"]] == ["Heading random M=1.00"]
    status, _, err = _run(capsys, "plot", "success", "--db", db, "--table", "table4",
                          "--row", "no such row", "--out", tmp_path / "z.png")  # fmt: skip
    assert status == 2 and "--row" in err
    # durations read the same rows
    d_png = tmp_path / "d.png"
    status, text, err = _run(capsys, "plot", "durations", "--db", db, "--table", "table4",
                             "--controller", "zero", "--out", d_png, "--json")  # fmt: skip
    assert status == 0, err
    assert {r["label"] for r in json.loads(text)["rows"]} == {
        "Heading random M=0.25", "Heading random M=1.00",
    }  # fmt: skip
    with pytest.raises(ValueError, match="two entries"):
        success_panels_figure([{"panel": "a", "series": "s", "x": "1", "runs": 0}] * 2)
    with pytest.raises(ValueError, match="fraction"):
        success_panels_figure([{"panel": "a", "series": "s", "x": "1", "runs": 2,
                                "success_rate": 50, "ci_low": 0, "ci_high": 1}])  # fmt: skip
