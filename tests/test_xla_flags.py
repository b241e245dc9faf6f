"""The CPU backend's Eigen threading flag: set for CPU runs, never over the user's own value."""

import os

import pytest

from wr2l_jax import _xla_flags


@pytest.mark.parametrize(
    "given,expected",
    [
        ("", "--xla_cpu_multi_thread_eigen=false"),
        ("--xla_force_host_platform_device_count=4",
         "--xla_force_host_platform_device_count=4 --xla_cpu_multi_thread_eigen=false"),
        ("--xla_cpu_multi_thread_eigen=true", "--xla_cpu_multi_thread_eigen=true"),
    ],
)
def test_cpu_runs_get_single_threaded_eigen_unless_the_user_chose(monkeypatch, given, expected):
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    monkeypatch.setenv("XLA_FLAGS", given)
    _xla_flags.apply()
    assert os.environ["XLA_FLAGS"] == expected


def test_gpu_machines_keep_their_flags(monkeypatch):
    monkeypatch.setenv("JAX_PLATFORMS", "cuda")
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_autotune_level=2")
    monkeypatch.setattr(_xla_flags.os.path, "exists", lambda path: path == "/dev/nvidiactl")
    _xla_flags.apply()
    assert os.environ["XLA_FLAGS"] == "--xla_gpu_autotune_level=2"

