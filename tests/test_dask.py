"""The evaluation layer on a real Dask cluster: a `dask scheduler` and `dask worker` processes
started here on loopback; crane tune and the anti-swing survey give on it exactly what they
give on local processes."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pytest.importorskip("deap")

from runtime.experiments import reproduce, tune
from runtime.experiments.evaluate import Pool

DASK = Path(sys.executable).with_name("dask")
START_TIMEOUT_S = 120.0  # a loaded 2-core machine starts a worker's interpreter slowly
SHORT = """name: short
start: {slew: 0.0, main: 1.30, knuckle: 1.90, telescope: 2.0}
points:
  - {slew: 0.15, main: 1.40, knuckle: 1.80}
"""


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two single-threaded worker processes, all bound to 127.0.0.1."""
    if not DASK.exists():
        pytest.skip(f"no dask command beside {sys.executable}")
    tmp = tmp_path_factory.mktemp("dask")
    info = tmp / "scheduler.json"
    env = dict(os.environ)
    logs = [open(tmp / "scheduler.log", "w"), open(tmp / "worker.log", "w")]  # noqa: SIM115
    scheduler = subprocess.Popen(
        [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
         "--scheduler-file", str(info)],
        stdout=logs[0], stderr=subprocess.STDOUT, cwd=tmp, env=env,
    )  # fmt: skip
    procs = [scheduler]
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not info.exists() and time.monotonic() < deadline:
            assert scheduler.poll() is None, (tmp / "scheduler.log").read_text()
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:"), address
        worker = subprocess.Popen(
            [str(DASK), "worker", address, "--host", "127.0.0.1", "--nworkers", "2",
             "--nthreads", "1", "--no-dashboard", "--local-directory", str(tmp / "work")],
            stdout=logs[1], stderr=subprocess.STDOUT, cwd=tmp, env=env,
        )  # fmt: skip
        procs.append(worker)
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
            hosts = {w["host"] for w in client.scheduler_info()["workers"].values()}
        assert hosts == {"127.0.0.1"}
        yield address
    finally:
        for p in reversed(procs):
            _stop(p)
        for f in logs:
            f.close()


def test_tune_on_dask_gives_the_local_result(cluster, tmp_path):
    path = tmp_path / "short.yaml"
    path.write_text(SHORT)
    argv = [str(path), "--seed", "2", "--generations", "2", "--population", "5"]
    assert tune.main([*argv, "--out", str(tmp_path / "local"), "--jobs", "2"]) == 0
    assert tune.main([*argv, "--out", str(tmp_path / "dask"), "--scheduler", cluster]) == 0
    local, dask = (
        json.loads((tmp_path / d / "result.json").read_text()) for d in ("local", "dask")
    )
    assert dask["backend"].startswith(f"Dask at {cluster} (2 workers")
    for key in ("f_hand", "f_best", "gains", "history", "evaluations", "terms_best"):
        assert dask[key] == local[key], key
    assert dask["f_best"] < dask["f_hand"]

    def evaluations(d):  # every evaluation, whatever order they finished in
        lines = (tmp_path / d / "evaluations.jsonl").read_text().splitlines()[1:]
        return sorted(lines)

    assert evaluations("dask") == evaluations("local")
    assert (tmp_path / "dask/crane.diff").read_text() == (tmp_path / "local/crane.diff").read_text()


def test_the_survey_on_dask_gives_the_local_rows(cluster):
    with Pool(scheduler=cluster) as pool:
        on_dask = reproduce.survey(1, 5, pool=pool)
    assert on_dask == reproduce.survey(1, 5)
    assert [r["controller"] for r in on_dask] == ["anti_swing_2d", "anti_swing_3d_pf"]
