"""The heartbeat of a long phase names the step it is at."""

import re
import time

from wr2l_jax.progress import phase


def test_a_phase_heartbeat_names_the_step_it_is_at(capsys):
    with phase("a long thing, in full", every=0.05, short="thing") as now:
        time.sleep(0.3)
        now.doing("step two")
        time.sleep(0.3)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].endswith("] a long thing, in full"), lines
    named = next(i for i, line in enumerate(lines) if re.search(r"\] thing: step two \(at \d+ s\)$", line))
    before, after = lines[1:named], lines[named + 1 :]
    assert any(re.search(r"\] thing … \d+ s$", line) for line in before), lines
    assert not any("step two" in line for line in before), lines
    assert any(re.search(r"\] thing \(step two\) … \d+ s$", line) for line in after), lines


def test_a_silent_phase_says_nothing(capsys):
    with phase("quiet", enabled=False, every=0.01) as now:
        now.doing("a step")
        time.sleep(0.05)
    assert capsys.readouterr().err == ""
