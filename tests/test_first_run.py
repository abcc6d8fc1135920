"""The first-run experience: the compile notice and ``vformation warmup``, ``play``
printing each step as it is played, and the progress bars of ``render``."""

from __future__ import annotations

import importlib.util
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import pytest

from vformation import warmup
from vformation.cli import main
from vformation.cli.play import _play_row
from vformation.warmup import NOTICE, KernelGroup, cold_groups, ensure_compiled, kernel_is_cached

ROOT = Path(__file__).resolve().parents[1]

# the zero controller against 2 steps of random displacements of at most 0.1: no planning
COIN = ["--game", "rdg", "--M", "0.1", "--attack-steps", "2", "--recovery-steps", "2",
        "--controller", "zero"]  # fmt: skip

KERNEL_SOURCE = """
import numba


@numba.njit(cache=True)
def twice(x):
    return 2.0 * x
"""


def _load(path: Path, name: str):
    """Import ``path`` as a new module ``name`` (a fresh dispatcher, as in a new process)."""
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def kernel_file(tmp_path, monkeypatch):
    """A module with one ``cache=True`` kernel, cached in a fresh folder."""
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "numba-cache"))
    path = tmp_path / "tiny_kernels.py"
    path.write_text(KERNEL_SOURCE)
    yield path
    for name in [m for m in sys.modules if m.startswith("tiny_kernels")]:
        del sys.modules[name]


# ------------------------------------------------------------------ cache detection
def test_kernel_is_cached_reads_numbas_index(kernel_file):
    first = _load(kernel_file, "tiny_kernels_a")
    assert not kernel_is_cached(first.twice)  # nothing compiled or cached yet
    assert first.twice(1.5) == 3.0
    assert kernel_is_cached(first.twice)
    # a new dispatcher of the same source (a later process) finds the cache index
    again = _load(kernel_file, "tiny_kernels_b")
    assert not again.twice.signatures
    assert kernel_is_cached(again.twice)
    assert not again.twice.signatures  # the check compiled and loaded nothing
    # an edit of the file makes the cache stale: numba would compile again
    kernel_file.write_text(KERNEL_SOURCE + "\n# edited\n")
    os.utime(kernel_file, (1e9, 1e9))
    edited = _load(kernel_file, "tiny_kernels_c")
    assert not kernel_is_cached(edited.twice)


def test_kernel_is_cached_rejects_a_kernel_without_a_cache():
    @numba.njit
    def no_cache(x):
        return x

    with pytest.raises(TypeError, match="cache=True"):
        kernel_is_cached(no_cache)
    with pytest.raises(TypeError, match="cache=True"):
        kernel_is_cached(len)


def test_ensure_compiled_notices_once_and_only_when_cold(kernel_file, monkeypatch, capsys):
    ran: list[str] = []

    def run() -> None:
        ran.append("tiny")
        sys.modules["tiny_kernels"].twice(2.0)

    _load(kernel_file, "tiny_kernels")
    group = KernelGroup("tiny", "a test kernel", (("tiny_kernels", "twice"),), run)
    monkeypatch.setattr(warmup, "_BY_NAME", {"tiny": group})
    monkeypatch.setattr(warmup, "COMMAND_GROUPS", {"play": ("tiny",), "plot": ("tiny",)})
    assert [g.name for g in cold_groups(["tiny"])] == ["tiny"]
    assert ensure_compiled("smc") is False  # compiles none of these groups
    assert ensure_compiled("plot") is False  # only `plot horizons` plays a game
    assert capsys.readouterr().err == "" and ran == []

    assert ensure_compiled("play") is True
    err = capsys.readouterr().err
    assert err.count(NOTICE) == 1 and ran == ["tiny"]
    assert "[1/1] tiny (a test kernel) ..." in err and "compiled in" in err
    # a later process: a fresh module, the same cache
    _load(kernel_file, "tiny_kernels")
    assert cold_groups(["tiny"]) == []
    assert ensure_compiled("play") is False
    assert capsys.readouterr().err == "" and ran == ["tiny"]
    with pytest.raises(ValueError, match="unknown kernel group 'nope'"):
        cold_groups(["nope"])


def test_each_group_compiles_the_kernels_it_names():
    for group in warmup.GROUPS:
        dispatchers = group.dispatchers()
        for d in dispatchers:
            assert d._cache.__class__.__name__ == "FunctionCache", d  # cache=True
        group.run()
        assert all(d.signatures for d in dispatchers), group.name
        assert group.name not in [g.name for g in cold_groups([group.name])]
    assert set(warmup.COMMAND_GROUPS.get("render", ())) == {"model", "planners", "neural", "render"}


def test_warmup_command_skips_what_is_compiled(capsys):
    assert main(["warmup", "--group", "model"]) == 0
    assert main(["warmup", "--group", "model"]) == 0  # now surely compiled
    out = capsys.readouterr().out
    assert "already compiled (model)" in out
    assert main(["warmup", "--group", "render", "--force"]) == 0
    out = capsys.readouterr().out
    assert "[1/1] render" in out and "done in" in out
    assert main(["warmup", "--group", "nope"]) == 2


# ------------------------------------------------------------------------ streaming
def test_play_prints_each_step_as_it_is_played(monkeypatch, capsys):
    import vformation_env.match as match

    real = match.play_match
    printed: list[tuple[int, str]] = []  # (t, what stdout got since the step before)

    def spy(*args, on_step, **kwargs):
        def step(outcome, c_info, a_info):
            on_step(outcome, c_info, a_info)
            printed.append((outcome.t, capsys.readouterr().out))

        return real(*args, on_step=step, **kwargs)

    monkeypatch.setattr(match, "play_match", spy)
    # the attacker picks the birds to remove at t = 0
    argv = ["play", "--game", "rbg", "--R", "2", "--m", "3", "--controller", "zero"]
    assert main(argv) == 0
    tail = capsys.readouterr().out
    assert [t for t, _ in printed] == [1, 2, 3]
    head = printed[0][1].splitlines()
    assert head[0].startswith("RBG R=2") and head[2].split()[:2] == ["t", "J"]
    # the rows t = 0 and 1 were out when step 1 ended, each later row when its step did
    assert [line.split()[0] for line in head[3:]] == ["0", "1"]
    for t, out in printed[1:]:
        assert [line.split()[0] for line in out.splitlines()] == [str(t)]
    assert tail.startswith("attacker won") and "removed birds" in tail
    # the same rows as the JSON trajectory, whose t = 0 is the state after the removal
    monkeypatch.setattr(match, "play_match", real)
    assert main([*argv, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    rows = [_play_row(r, result["phi"], result["counted_from"]) for r in result["trajectory"]]
    assert rows == head[3:] + [out.rstrip("\n") for _, out in printed[1:]]
    assert result["trajectory"][0]["J"] == result["extra"]["J0"]


# ---------------------------------------------------------------------- render bars
class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_render_shows_progress_bars_on_a_terminal_only(monkeypatch, capsys, tmp_path):
    pytest.importorskip("PIL")
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert main(["render", *COIN, "--save", str(tmp_path / "a.gif"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    bars, steps = terminal.getvalue(), result["steps"]
    assert "playing: 100%" in bars and f"{steps}/{steps} [" in bars and " steps/s" in bars
    frames = result["frames"]  # t = 0 .. steps
    assert "drawing: 100%" in bars and f"{frames}/{frames} [" in bars and " frames/s" in bars
    terminal.seek(0)
    terminal.truncate()
    assert main(["render", *COIN, "--save", str(tmp_path / "b.gif"), "--no-progress"]) == 0
    assert "drawing" not in terminal.getvalue()
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # not a terminal: no bars either
    assert main(["render", *COIN, "--save", str(tmp_path / "c.gif")]) == 0
    assert "drawing" not in sys.stderr.getvalue()
    assert f"animation of {frames} frames" in capsys.readouterr().out


# ------------------------------------------------------------------ a cold process
def _vformation(*argv: str, cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "vformation", *argv],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=900,
        check=False,
    )


@pytest.mark.slow
def test_a_fresh_cache_says_it_compiles_once_then_starts_at_once(tmp_path):
    # about 1-3 minutes: every kernel of the game compiles into an empty cache
    cache = tmp_path / "numba-cache"
    argv = ("play", "--game", "rbg", "--remove", "2", "--m", "2", "--h-max", "2")
    first = _vformation(*argv, cache=cache)
    assert first.returncode == 0, first.stderr
    assert first.stderr.count(NOTICE) == 1, first.stderr
    assert "[1/2] model" in first.stderr and "[2/2] planners" in first.stderr
    assert any(cache.rglob("*.nbi"))
    second = _vformation(*argv, cache=cache)
    assert second.returncode == 0, second.stderr
    assert NOTICE not in second.stderr and "compil" not in second.stderr
    # the same game (the last line is the wall time)
    assert second.stdout.splitlines()[:-1] == first.stdout.splitlines()[:-1]
    done = _vformation("warmup", "--group", "model", "--group", "planners", cache=cache)
    assert "already compiled" in done.stdout, done.stdout + done.stderr
