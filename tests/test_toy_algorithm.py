"""Adding an algorithm is one module (tests/toy_algorithm.py) plus one registration line: the new name then trains
with ``wr2l train``, evaluates with ``wr2l eval`` and enters a figure script's table, as a user runs them."""

import json
import os
import subprocess
import sys
import textwrap

from test_figures import figure_argv

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# One process, as a user's script would be: the registration line, then the commands (and figure) it runs.
DRIVER = textwrap.dedent(
    """
    import runpy, sys
    sys.path[:0] = [{tests!r}, {experiments!r}]
    from wr2l_jax.algorithm_table import AlgorithmEntry, register
    register(AlgorithmEntry("toy", "toy_algorithm:TOY", "PPO at 0.9 x phi0"))  # the one registration line

    from wr2l_jax.cli import main
    for argv in {commands!r}:
        if argv[0] == "figure":
            sys.argv = argv[1:]
            runpy.run_path(argv[1], run_name="__main__")  # fig2's own main, with this process's table
        elif main(argv) != 0:
            sys.exit(f"wr2l {{argv[0]}} failed")
    """
)


def test_a_registered_toy_algorithm_trains_evaluates_and_enters_a_figure_table(tmp_path):
    run = str(tmp_path / "toy-run")
    commands = [
        [*"train --env cartpole --algo toy --preset smoke --set outer_iterations=2 --out".split(), run],
        ["eval", run, "--random", "2", "--episodes", "1", "--max-steps", "20", "--out", str(tmp_path / "eval")],
        ["figure", *figure_argv(tmp_path / "figure", "toy", "toy")],
    ]
    driver = DRIVER.format(
        tests=os.path.join(REPO, "tests"), experiments=os.path.join(REPO, "experiments"), commands=commands
    )
    proc = subprocess.run([sys.executable, "-c", driver], cwd=REPO, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(os.path.join(run, "config.json")) as f:
        assert json.load(f)["algo"] == "toy"
    assert "toy on cartpole: 2 outer iterations" in proc.stdout and f"run directory: {run}" in proc.stdout
    assert "toy ×0.9 seed 0" in proc.stdout  # wr2l eval's label: the name with the entry's detail
    table = (tmp_path / "figure" / "fig2_cartpole.md").read_text()
    assert "| toy ×0.9 | 1 |" in table
