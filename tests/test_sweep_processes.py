"""Sweeps across devices and processes, in subprocesses (the device count is fixed when JAX
starts): 2 CPU devices write the same file as 1; two ``jax.distributed`` processes on
localhost write the same file; a sweep killed with SIGKILL after its first chunk and resumed
writes the same file as an uninterrupted run.

Each subprocess compiles the chunk program once; they share a compilation cache folder.
"""

import os
import signal
import socket
import subprocess
import sys
import textwrap

import pytest

H = "thrusters.port.position[2],thrusters.starboard.position[2]"
CP = "drag.cp_pos[0][2]"
VARY = [f"{H}=-0.04:0.03:4", f"{CP}=-0.0508:0:4"]  # 16 variants: 2 blocks of 8
SWEEP = [
    "sweep",
    "auviking",
    "--scenario",
    "surge",
    "--duration",
    "2",
    "--dt",  # the step of the killed library run (a chosen one would differ)
    "0.001",
    "--chunk",
    "8",
    "--vary",
    VARY[0],
    "--vary",
    VARY[1],
    "--quiet",
]
TIMEOUT = 300


def env_with(devices: int, cache) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    env["AUVJAX_CACHE_DIR"] = str(cache)
    env["JAX_PLATFORMS"] = "cpu"
    return env


def cli(args, env, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "auvjax.cli", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def run_cli(args, env):
    p = cli(args, env)
    out, err = p.communicate(timeout=TIMEOUT)
    assert p.returncode == 0, err[-2000:]
    return out, err


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("xla-cache")


@pytest.fixture(scope="module")
def one_device_file(tmp_path_factory, cache):
    out = tmp_path_factory.mktemp("one") / "sweep.csv"
    _, err = run_cli([*SWEEP, "--out", str(out)], env_with(1, cache))
    return out


@pytest.mark.slow
def test_two_devices_write_the_same_file_as_one(one_device_file, tmp_path, cache):
    out = tmp_path / "sweep.csv"
    run_cli([*SWEEP, "--out", str(out)], env_with(2, cache))
    text = out.read_text()
    assert text.count("\n") == 15 + 16  # metadata, header, 16 rows
    assert out.read_bytes() == one_device_file.read_bytes()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_distributed_processes_write_the_same_file(one_device_file, tmp_path, cache):
    out = tmp_path / "sweep.csv"
    port = free_port()
    procs = [
        cli(
            [
                *SWEEP,
                "--out",
                str(out),
                "--coordinator",
                f"localhost:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ],
            env_with(1, cache),
        )
        for i in range(2)
    ]
    results = [p.communicate(timeout=TIMEOUT) for p in procs]
    for p, (_, err) in zip(procs, results, strict=True):
        assert p.returncode == 0, err[-2000:]
    assert out.read_bytes() == one_device_file.read_bytes()
    assert sorted(os.listdir(tmp_path)) == ["sweep.csv"]  # part files merged and removed


KILL_AFTER_FIRST_CHUNK = textwrap.dedent(
    """
    import os, signal, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    from auvjax import BUILTIN_SCENARIOS, load_vehicle
    from auvjax.design import sweep as sw
    vehicle = load_vehicle("auviking")
    variants = sw.parse_vary(vehicle, sys.argv[2:])
    scenario = BUILTIN_SCENARIOS["surge"].with_times(2.0)

    def kill(done, total, chunk, n_chunks):
        os.kill(os.getpid(), signal.SIGKILL)

    sw.sweep(vehicle, scenario, variants, out=sys.argv[1], block=8, progress=kill)
    """
)


@pytest.mark.slow
def test_killed_sweep_resumes_to_the_same_file(one_device_file, tmp_path, cache):
    out = tmp_path / "sweep.csv"
    p = subprocess.run(
        [sys.executable, "-c", KILL_AFTER_FIRST_CHUNK, str(out), *VARY],
        env=env_with(1, cache),
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert p.returncode == -signal.SIGKILL, p.stderr[-2000:]
    assert not out.exists()  # written whole at the end; the rows so far are beside it
    unfinished = out.with_name(out.name + ".unfinished")
    rows = [ln for ln in unfinished.read_text().splitlines() if ln[:1].isdigit()]
    assert len(rows) == 8  # the first block, appended whole before the kill
    out_text, _ = run_cli([*SWEEP, "--out", str(out), "--resume"], env_with(1, cache))
    assert out.read_bytes() == one_device_file.read_bytes()
