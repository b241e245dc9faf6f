"""The examples of docs/api.md run as written (one namespace, in order)."""

from __future__ import annotations

import pathlib
import re

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "api.md"


def test_api_examples_run():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 5
    namespace: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"{DOC.name}[block {i}]", "exec"), namespace)
    assert namespace["sweep"]["wasserstein_model"].shape[0] == 2
    assert namespace["by_seed"]["return_nominal"].shape[0] == namespace["by_lr"]["entropy"].shape[0] == 3
    # The injected algorithm trained its worlds where it said (pole length 1.1 m, +10 %).
    assert abs(float(namespace["custom_metrics"]["phi"][-1][0]) - 1.1) < 1e-5
