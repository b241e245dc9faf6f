"""The command line never surprises (issue 24): it refuses what it would silently ignore, names the file and the
value it rejects, stops at once on Ctrl-C, says where it wrote a run and answers ``--help`` without importing JAX.

Everything trains cartpole (pure JAX, seconds to compile); the run of the module fixture is reused."""

from __future__ import annotations

import contextlib
import io
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time

import pytest

from wr2l_jax.cli import main

WR2L = os.path.join(os.path.dirname(sys.executable), "wr2l")


def _main(argv: list[str]) -> tuple[int, str, str]:
    """``main(argv)`` in this process: its exit status (an argparse error's too), stdout and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exit_:
            code = exit_.code
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """A finished cartpole smoke run (4 outer iterations): its directory and what ``wr2l train`` printed."""
    out = str(tmp_path_factory.mktemp("smoke") / "run")
    code, stdout, stderr = _main(["train", "--env", "cartpole", "--preset", "smoke", "--out", out])
    assert code == 0, stderr[-3000:]
    return out, stdout, stderr


def _config_dir(tmp_path, text: str) -> str:
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(text)
    return str(run)


def _smoke_config_json(**changes) -> dict:
    from wr2l_jax.train.config import preset

    return {**preset("cartpole", "smoke").to_json(), **changes}


def test_init_and_the_ball_check_name_each_step_as_they_reach_it(smoke_run):
    """A long init says whether it is compiling or simulating: each step's line, in order, before the next."""
    _, _, err = smoke_run
    steps = [
        "initialising: compiling the bucket's collection, H0's estimate and the worlds' reset (at ",
        "initialising: collecting the bucket, estimating H0 and the ball (at ",
        "initialised in ",
        "measuring the ball: compiling the held-out bucket's collection (at ",
        "measuring the ball: collecting the held-out bucket (at ",
        "measuring the ball: compiling the check (at ",
        "measuring the ball: measuring W (at ",
    ]
    at = [err.find(step) for step in steps]
    assert -1 not in at, [step for step, i in zip(steps, at, strict=True) if i < 0]
    assert at == sorted(at), err


# 1. --resume with another --env or --algo than the run's


@pytest.mark.parametrize(
    "flags, given, held",
    [
        (["--env", "cartpole_discrete"], "cartpole_discrete", "cartpole"),
        (["--env", "cartpole", "--algo", "ppo"], "ppo", "wr2l"),
    ],
)
def test_resume_refuses_another_env_or_algo(tmp_path, flags, given, held):
    run = _config_dir(tmp_path, json.dumps(_smoke_config_json()))
    code, _, err = _main(["train", *flags, "--resume", "--out", run])
    assert code == 2, err[-2000:]
    assert repr(given) in err and repr(held) in err, err
    assert "drop" in err and "another --out" in err, err
    assert not os.path.exists(os.path.join(run, "checkpoints")), "nothing may be trained"


def test_resume_says_where_it_starts(smoke_run):
    out, _, _ = smoke_run
    code, _, err = _main(["train", "--resume", "--out", out])  # --env and --algo come from the run
    assert code == 0, err[-2000:]
    assert f"resuming {out} at outer iteration 4 of 4" in err, err
    # From a checkpoint nothing of init runs: no bucket is collected, no init program compiled.
    assert "collecting the bucket" not in err and "initialised in" not in err, err


# 2. Ctrl-C stops at once, with one line and status 130


def _lines(stream, into: queue.Queue) -> None:
    for line in iter(stream.readline, ""):
        into.put((time.monotonic(), line))
    into.put((time.monotonic(), None))


# The child starts with SIGINT at its default, as under a terminal, whatever this suite inherited: a suite started
# in the background of a script (`make test &`) inherits SIGINT ignored, and Python then installs no handler.
AS_FROM_A_TERMINAL = (
    sys.executable,
    "-c",
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); os.execv(sys.argv[1], sys.argv[1:])",
)


@pytest.mark.parametrize("phase", ["collecting the bucket", "compiling the training chunk"])
def test_ctrl_c_stops_at_once_with_one_line_and_status_130(tmp_path, phase):
    out = str(tmp_path / "run")
    start = time.monotonic()
    proc = subprocess.Popen(
        [
            *AS_FROM_A_TERMINAL,
            WR2L,
            "--no-compile-cache",
            "train",
            "--env",
            "cartpole",
            "--preset",
            "smoke",
            "--out",
            out,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(proc.stderr, lines), daemon=True).start()
    seen, times = [], [start]
    try:
        while True:
            at, line = lines.get(timeout=120)
            assert line is not None, "".join(seen)
            seen.append(line)
            times.append(at)
            if phase in line:
                break
        proc.send_signal(signal.SIGINT)
        interrupted = time.monotonic()
        code = proc.wait(timeout=30)
        stopped = time.monotonic()
    finally:
        proc.kill()
    rest = []
    while (item := lines.get(timeout=10))[1] is not None:
        rest.append(item[1])
    err = "".join(seen + rest)
    assert code == 130, err
    assert stopped - interrupted < 5, (stopped - interrupted, err)
    assert f"interrupted at outer iteration 0; continue with `wr2l train --out {out} --resume`" in err, err
    assert "Traceback" not in err, err
    assert times[1] - start < 5, ("the first line came late", seen[0])
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert max(gaps) < 12, ("no heartbeat for", max(gaps), seen)


# 3. ε must be finite and >= 0


@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
@pytest.mark.parametrize("command", [["ball", "cartpole"], ["train", "--env", "cartpole"]])
def test_a_negative_or_non_finite_epsilon_is_an_argument_error(command, value):
    code, out, err = _main([*command, "--epsilon", value])
    assert code == 2 and not out, out
    assert "argument --epsilon" in err and value in err and "ε ≥ 0" in err, err


# 4. a broken config.json is named, with the field and why


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "config.json: not valid JSON (Expecting value: line 1 column 1"),
        ('{"env": "cartpole", "algo":', "config.json: not valid JSON ("),
        (json.dumps(_smoke_config_json(wr2l=3)), "config.json: field wr2l = 3: expected an object"),
        (
            json.dumps(_smoke_config_json(outer_iterations="four")),
            "config.json: field outer_iterations = 'four': expected a number",
        ),
    ],
    ids=["empty", "truncated", "wr2l-not-an-object", "string-for-a-number"],
)
@pytest.mark.parametrize(
    "command",
    [
        ["ball", "{run}"],
        ["eval", "{run}", "--random", "2"],
        ["train", "--env", "cartpole", "--resume", "--out", "{run}"],
        ["export", "{run}"],
    ],
    ids=["ball", "eval", "train-resume", "export"],
)
def test_a_broken_config_json_is_named_with_the_field_and_why(tmp_path, command, text, message):
    run = _config_dir(tmp_path, text)
    code, _, err = _main([word.format(run=run) for word in command])
    assert code == 2, err
    assert f"{os.path.join(run, 'config.json')}: " in err and message in err, err


# 5. train ends with a summary and the run directory; eval labels tell runs apart


def test_train_ends_with_a_summary_and_the_run_directory(smoke_run):
    out, stdout, _ = smoke_run
    assert stdout.rstrip().endswith(f"run directory: {out}"), stdout
    assert "return at φ0" in stdout and "worst case" in stdout and "wall-clock" in stdout, stdout
    assert not stdout.lstrip().startswith("{"), stdout


def test_train_json_prints_the_summary(smoke_run):
    out, _, _ = smoke_run
    code, stdout, err = _main(["train", "--resume", "--out", out, "--json"])
    assert code == 0, err
    with open(os.path.join(out, "summary.json")) as f:
        assert json.loads(stdout) == json.load(f)


def test_eval_labels_tell_a_smoke_and_a_paper_run_apart():
    from wr2l_jax.cli.eval import run_labels
    from wr2l_jax.train.config import preset

    configs = [preset("cartpole", "smoke"), preset("cartpole", "paper"), preset("cartpole", "smoke", algo="ppo")]
    labels = run_labels(configs, ["a", "b", "c"])
    assert labels[0] == "wr2l ε=0.01 smoke seed 0" and "paper" in labels[1] and labels[2] == "ppo seed 0"
    same = run_labels([configs[0], configs[0]], ["x/one", "x/two"])
    assert same[0] != same[1] and "one" in same[0] and "two" in same[1]


def test_eval_labels_runs_of_one_seed_at_two_budgets_apart(smoke_run, tmp_path):
    shorter = str(tmp_path / "shorter")
    code, _, err = _main(
        ["train", "--env", "cartpole", "--preset", "smoke", "--set", "outer_iterations=2", "--out", shorter]
    )
    assert code == 0, err[-2000:]
    code, stdout, err = _main(
        ["eval", smoke_run[0], shorter, "--random", "2", "--episodes", "1", "--max-steps", "20", "--out", str(tmp_path)]
    )
    assert code == 0, err[-2000:]
    with open(tmp_path / "eval.json") as f:
        labels = [r["label"] for r in json.load(f)["runs"]]
    assert len(set(labels)) == 2 and "smoke" in labels[0], labels


# 6. --help and argument errors answer at once: the command line imports JAX only inside its commands


def _timed(*argv: str) -> tuple[float, subprocess.CompletedProcess]:
    start = time.perf_counter()
    proc = subprocess.run([WR2L, *argv], capture_output=True, text=True, timeout=120)
    return time.perf_counter() - start, proc


@pytest.mark.parametrize(
    "argv, code, text",
    [
        (["--help"], 0, "usage: wr2l"),
        (["train", "--help"], 0, "--resume"),
        (["trian"], 2, "invalid choice: 'trian'"),
        (["train", "--env", "nope"], 2, "invalid choice: 'nope'"),
    ],
)
def test_help_and_argument_errors_answer_at_once(argv, code, text):
    seconds, proc = _timed(*argv)
    assert proc.returncode == code and text in proc.stdout + proc.stderr, proc.stderr
    assert seconds < 2, f"wr2l {' '.join(argv)} took {seconds:.1f} s"


def test_the_command_line_does_not_import_jax_before_a_command_runs():
    probe = (
        "import sys, wr2l_jax.cli as c; c.build_parser(); "
        "print(sorted(m for m in ('jax', 'mujoco', 'numpy') if m in sys.modules))"
    )
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.stdout.strip() == "[]", proc.stdout + proc.stderr


def test_the_parser_lists_every_algorithm_with_its_description_and_flags():
    from wr2l_jax.algorithm_table import ENTRIES

    code, out, _ = _main(["train", "--help"])
    text = "".join(out.split())  # argparse wraps the help, at spaces and after hyphens
    assert code == 0
    for entry in ENTRIES.values():
        assert "".join(f"{entry.name}: {entry.description}".split()) in text
        for flag in entry.flags:
            assert f"--{flag.dest.replace('_', '-')}" in text


def test_a_flag_of_another_algorithms_settings_is_refused():
    from wr2l_jax.cli import build_parser
    from wr2l_jax.cli.train import train_overrides

    args = build_parser().parse_args(["train", "--env", "cartpole", "--algo", "ppo", "--alpha", "0.2"])
    with pytest.raises(ValueError, match=r"--alpha sets a setting of pr-mdp, nr-mdp, not of algo 'ppo'"):
        train_overrides(args)
    args = build_parser().parse_args(["train", "--env", "cartpole", "--algo", "nr-mdp", "--alpha", "0.2"])
    assert train_overrides(args)["learner.hyper.alpha"] == 0.2


def test_the_parser_names_the_compile_cache_variable_of_compile_cache():
    from wr2l_jax import cli, compile_cache

    assert cli.CACHE_ENV == compile_cache.ENV
