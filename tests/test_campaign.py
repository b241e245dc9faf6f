"""The GPU campaign's mechanics on the CPU: stage status, time limits, resume and the one-archive result."""

import importlib.util
import json
import os
import sys
import tarfile
import time

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def campaign():
    spec = importlib.util.spec_from_file_location("campaign", os.path.join(REPO, "experiments", "campaign.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules["campaign"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _stage(campaign, name, code, timeout_s=60.0):
    return campaign.Stage(name, (("python", "-c", code),), timeout_s=timeout_s, what="test")


def test_stage_done_timeout_failed(campaign, tmp_path):
    root = str(tmp_path)
    write = "import os, sys; d = sys.argv[-1]; open(os.path.join(d, 'r.json'), 'w').write('{}')"
    ok = campaign.Stage("ok", (("python", "-c", write, "{out}"),), timeout_s=60, what="test")
    assert campaign.run_stage(ok, root, 60, "cpu")["status"] == "done"
    assert os.path.exists(tmp_path / "ok" / "r.json")
    slow = _stage(campaign, "slow", "import time; time.sleep(30)")
    record = campaign.run_stage(slow, root, 1.0, "cpu")
    assert record["status"] == "timeout" and record["wall_s"] < 20
    bad = _stage(campaign, "bad", "raise SystemExit(3)")
    assert campaign.run_stage(bad, root, 60, "cpu")["commands"][0]["exit_code"] == 3
    assert [campaign.stage_status(n, root) for n in ("ok", "slow", "bad", "never")] == [
        "done",
        "timeout",
        "failed",
        None,
    ]


def test_stages_compile_into_the_repositorys_cache_unless_told_otherwise(campaign, tmp_path, monkeypatch):
    show = "import os, sys; open(os.path.join(sys.argv[-1], 'cache'), 'w').write(os.environ['WR2L_COMPILE_CACHE'])"
    stage = campaign.Stage("cache", (("python", "-c", show, "{out}"),), timeout_s=60, what="test")
    monkeypatch.delenv("WR2L_COMPILE_CACHE", raising=False)
    campaign.run_stage(stage, str(tmp_path), 60, "cpu")
    assert (tmp_path / "cache" / "cache").read_text() == os.path.join(REPO, ".xla_cache")
    monkeypatch.setenv("WR2L_COMPILE_CACHE", str(tmp_path / "elsewhere"))
    campaign.run_stage(stage, str(tmp_path), 60, "cpu")
    assert (tmp_path / "cache" / "cache").read_text() == str(tmp_path / "elsewhere")


def test_archive_keeps_results_and_each_runs_latest_checkpoint(campaign, tmp_path):
    stage = tmp_path / "s"
    run = stage / "runs" / "r1"
    for step in ("2", "10"):
        (run / "checkpoints" / step / "state").mkdir(parents=True)
        (run / "checkpoints" / step / "state" / "array.bin").write_bytes(b"0" * 10)
    (run / "checkpoints" / "tmp-9").mkdir()
    (run / "tb").mkdir()
    (run / "tb" / "events.json").write_text("{}")
    (run / "summary.json").write_text("{}")
    (stage / "weights.bin").write_bytes(b"0" * 10)
    (stage / "stage.json").write_text(json.dumps({"status": "timeout"}))
    path = tmp_path / "out" / "c.tar.gz"
    campaign.write_archive(str(path), str(tmp_path), ["s"])
    with tarfile.open(path) as tar:
        files = sorted(m.name for m in tar.getmembers() if m.isfile())
    base = os.path.basename(str(tmp_path))
    assert files == [
        f"{base}/s/runs/r1/checkpoints/10/state/array.bin",  # step 10 is the latest (not "2": steps sort as numbers)
        f"{base}/s/runs/r1/summary.json",
        f"{base}/s/stage.json",
    ]
    # A checkpoint older than the call (a finished group's, or one a warm machine kept) is not packed again.
    campaign.write_archive(str(path), str(tmp_path), ["s"], since=time.time() + 60)
    with tarfile.open(path) as tar:
        assert not [m.name for m in tar.getmembers() if "checkpoints" in m.name]


def test_resume_skips_done_and_unknown_stage_errors(campaign, tmp_path, monkeypatch, capsys):
    counter = tmp_path / "count.txt"
    code = f"open({str(counter)!r}, 'a').write('x')"
    monkeypatch.setitem(campaign.STAGES, "count", _stage(campaign, "count", code))
    root = str(tmp_path / "root")
    for _ in range(2):
        assert campaign.main(["count", "--resume", "--root", root]) == 0
    assert counter.read_text() == "x"
    assert "already done" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        campaign.main(["nonsense", "--root", root])
    assert "unknown stage(s) nonsense; allowed:" in capsys.readouterr().err


def test_an_archived_checkpoint_restores_on_a_fresh_machine(campaign, tmp_path):
    """The latest step alone, unpacked elsewhere, is what orbax's manager finds and restores (the resume path)."""
    import numpy as np
    import orbax.checkpoint as ocp

    checkpoints = tmp_path / "here" / "s" / "runs" / "r1" / "checkpoints"
    options = ocp.CheckpointManagerOptions(max_to_keep=2, enable_async_checkpointing=False)
    manager = ocp.CheckpointManager(str(checkpoints), options=options)
    for step in (1, 2):
        manager.save(step, args=ocp.args.StandardSave({"x": np.full(3, float(step))}))
    manager.wait_until_finished()
    path = tmp_path / "c.tar.gz"
    campaign.write_archive(str(path), str(tmp_path / "here"), ["s"])
    fresh = tmp_path / "fresh"
    with tarfile.open(path) as tar:
        tar.extractall(fresh, filter="data")
    restored = ocp.CheckpointManager(str(fresh / "here" / "s" / "runs" / "r1" / "checkpoints"))
    assert restored.latest_step() == 2 and restored.all_steps() == [2]
    state = restored.restore(2, args=ocp.args.StandardRestore({"x": np.zeros(3)}))
    np.testing.assert_array_equal(state["x"], np.full(3, 2.0))


def test_a_stage_cut_short_says_which_run_directories_the_next_call_carries(campaign, tmp_path, monkeypatch, capsys):
    """Checkpoints are ignored by git: a stage that timed out names the run directories whose checkpoints this call
    wrote, so the next device call carries exactly those, not a shared folder's finished runs from earlier calls; a
    finished stage or one without checkpoints says nothing."""
    root = tmp_path / "campaign"
    old = root / "shared" / "runs" / "done-run" / "checkpoints" / "20"
    old.mkdir(parents=True)
    (old / "state.bin").write_bytes(b"0")
    os.utime(old / "state.bin", (1.0, 1.0))  # written by an earlier call
    step = str(root / "shared" / "runs" / "cut-run" / "checkpoints" / "3")
    write = (
        f"import os, time; os.makedirs({step!r}); open(os.path.join({step!r}, 's.bin'), 'w').write('x'); time.sleep(30)"
    )
    cut = campaign.Stage("cut", (("python", "-c", write),), 3.0, "test", shared="shared")
    monkeypatch.setitem(campaign.STAGES, "cut", cut)
    monkeypatch.setitem(campaign.STAGES, "quick", _stage(campaign, "quick", "pass"))
    assert campaign.main(["quick", "cut", "--root", str(root)]) == 0
    out = capsys.readouterr().out
    assert "cut continues from its checkpoints" in out
    assert json.dumps([os.path.join("campaign", "shared", "runs", "cut-run")]) in out
    # A later session's fresh clone has no ignored files: the message says how to commit the checkpoints.
    assert f"git add -f {os.path.join('campaign', 'shared', 'runs', 'cut-run', 'checkpoints')}" in out
    assert "quick continues" not in out and "done-run" not in out
    # The record travels in the archive: whoever lists the stages next sees what to carry.
    assert campaign.stage_record("cut", str(root))["carry"] == [os.path.join("campaign", "shared", "runs", "cut-run")]
    assert "carry" not in campaign.stage_record("quick", str(root))
    assert campaign.main(["--list", "--root", str(root)]) == 0
    listed = [line for line in capsys.readouterr().out.splitlines() if line.startswith("cut ")]
    assert listed and "resume carrying" in listed[0] and "cut-run" in listed[0]


def test_each_stage_says_at_its_start_how_long_it_may_run_and_what_bounds_it(campaign, tmp_path, monkeypatch, capsys):
    """A stage runs for at most its own limit, which a longer ``--deadline-s`` does not lift (a CPU run with a long
    deadline was cut at 540 s, unannounced): the start line names the bound and where the log is."""
    root = str(tmp_path / "campaign")
    monkeypatch.setitem(campaign.STAGES, "quick", _stage(campaign, "quick", "pass"))
    assert campaign.main(["quick", "--root", root, "--deadline-s", "5400"]) == 0
    limit = campaign.STAGES["quick"].timeout_s
    started = f"quick: running, for at most {limit:.0f} s (its own limit); log: {root}/quick/log.txt"
    assert started in capsys.readouterr().out
    assert campaign.main(["quick", "--root", root, "--deadline-s", "40"]) == 0
    assert "quick: running, for at most 40 s (what the deadline leaves)" in capsys.readouterr().out


def test_a_large_archive_comes_back_in_parts_that_unpack_whole(campaign, tmp_path, monkeypatch):
    """Over the part size the archive is numbered parts (none of them over it), the whole file removed; unpacking
    the parts gives every file back; a smaller archive written later to the same path replaces the stale parts."""
    stage = tmp_path / "root" / "s"
    stage.mkdir(parents=True)
    payload = os.urandom(5000)  # random: gzip cannot shrink it under the part size
    (stage / "big.npz").write_bytes(payload)
    (stage / "stage.json").write_text("{}")
    monkeypatch.setattr(campaign, "ARCHIVE_PART_BYTES", 2000)
    path = tmp_path / "out" / "c.tar.gz"
    parts = campaign.write_archive(str(path), str(tmp_path / "root"), ["s"])
    assert len(parts) == 3 and not path.exists()
    assert [os.path.basename(p) for p in parts] == ["c.tar.gz.part00", "c.tar.gz.part01", "c.tar.gz.part02"]
    assert all(os.path.getsize(p) <= 2000 for p in parts)
    campaign.unpack_archive(str(path), str(tmp_path / "here"))
    assert (tmp_path / "here" / "root" / "s" / "big.npz").read_bytes() == payload
    (stage / "big.npz").unlink()
    assert campaign.write_archive(str(path), str(tmp_path / "root"), ["s"]) == [str(path)]
    assert sorted(os.listdir(tmp_path / "out")) == ["c.tar.gz"]
    with pytest.raises(FileNotFoundError, match="no archive"):
        campaign.unpack_archive(str(tmp_path / "nowhere.tar.gz"), str(tmp_path / "here"))


def test_every_figure_stage_parses_with_its_scripts_command_line(campaign, tmp_path, monkeypatch):
    """A stage whose command its script rejects would cost a scarce device call to find out: each figure stage's
    arguments are parsed by that script's own ``arguments()`` here (choices of tasks, algorithms, baselines)."""
    monkeypatch.syspath_prepend(os.path.join(REPO, "experiments"))
    figure_stages = [s for s in campaign.STAGES.values() if s.commands[0][1].startswith("experiments/fig")]
    assert {s.shared for s in figure_stages} >= {"fig3", "fig3-walker2d", "fig4-halfcheetah", "fig5-halfcheetah"}
    scripts = {}
    for stage in figure_stages:
        command = campaign._resolve(stage.commands[0], str(tmp_path / "out"), str(tmp_path / "root"))
        script = os.path.join(REPO, command[1])  # the stage's path is the repository's, not pytest's directory
        if script not in scripts:
            spec = importlib.util.spec_from_file_location(os.path.basename(script)[:-3], script)
            scripts[script] = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(scripts[script])
        args = scripts[script].arguments().parse_args(command[2:])
        algo = stage.name.removeprefix(f"{stage.shared}-").removesuffix("-wide")
        assert args.preset == "paper" and args.algos == [algo], stage.name
