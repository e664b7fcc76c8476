"""The start-up check under an address-space limit (``ulimit -v``): one line and exit 3, never
a crash or OpenBLAS spinning deaf to SIGTERM."""

import os
import resource
import subprocess
import sys

import pytest

from uavpath.world.resources import MIN_ADDRESS_SPACE

SAMPLE = os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data", "osm")


def _limited(limit: int, *args: str, env=None) -> subprocess.CompletedProcess:
    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return subprocess.run(
        [sys.executable, *args],
        preexec_fn=cap,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )


@pytest.mark.parametrize("command", ["grid", "plan", "check"])
def test_a_limit_too_small_to_load_the_libraries_is_one_line_and_exit_3(tmp_path, command):
    # On main before the check, 400 MB left OpenBLAS spinning at start-up (the run never
    # ended, SIGTERM ignored) and 500-700 MB crashed (segfault, LLVM abort 134, bad_alloc).
    kotka = os.path.join(SAMPLE, "kotka.osm.pbf")
    extra = {
        "grid": ["--out", str(tmp_path / "g.npz")],
        "plan": ["--out", str(tmp_path / "p")],
        "check": [str(tmp_path / "m.waypoints")],
    }[command]
    r = _limited(400_000_000, "-m", "uavpath.cli", command, "--map", kotka, *extra)
    assert r.returncode == 3, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "ulimit -v" in lines[0] and "400 MB" in lines[0], r.stderr
    assert not (tmp_path / "g.npz").exists() and not (tmp_path / "p").exists()


def test_under_a_workable_limit_openblas_gets_one_thread_unless_the_user_chose():
    code = (
        "import os; from uavpath.world.resources import check_start; check_start(); "
        "print(os.environ.get('OPENBLAS_NUM_THREADS'))"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    r = _limited(MIN_ADDRESS_SPACE + (1 << 30), "-c", code, env=env)
    assert r.returncode == 0 and r.stdout.strip() == "1", r.stderr
    r = _limited(
        MIN_ADDRESS_SPACE + (1 << 30), "-c", code, env={**env, "OPENBLAS_NUM_THREADS": "2"}
    )
    assert r.stdout.strip() == "2", r.stderr
    # without a limit nothing is changed
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.stdout.strip() == "None", r.stderr


@pytest.mark.slow(11)
def test_the_sample_city_plans_at_the_stated_minimum(tmp_path):
    # The floor is not set so high that it refuses what works: the sample city's plan
    # completes under exactly MIN_ADDRESS_SPACE.
    kotka = os.path.join(SAMPLE, "kotka.osm.pbf")
    r = _limited(
        MIN_ADDRESS_SPACE,
        "-m",
        "uavpath.cli",
        "plan",
        "--map",
        kotka,
        "--algorithm",
        "astar",
        "--out",
        str(tmp_path / "p"),
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "p" / "astar.waypoints").exists()
