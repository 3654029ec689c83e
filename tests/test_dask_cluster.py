"""A real Dask cluster on loopback (a ``dask scheduler`` and ``dask worker`` processes): identify,
a train sweep and evaluate give on it exactly what they give locally, and a worker killed
mid-run costs only time."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from tests.helpers.rl import without_timing

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).parent / "dask"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not DASK.is_file(), reason="no dask command beside this Python"),
]


class Cluster:
    """A scheduler and ``n`` single-threaded workers (without nannies: a killed worker stays
    dead), every process ended by :meth:`close`."""

    def __init__(self, folder: Path, n: int = 2):
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []
        env = {**os.environ, "PYTHONPATH": str(ROOT), "VSLEARN_QUIET": "1", "MPLBACKEND": "Agg"}
        file = folder / "scheduler.json"
        log = open(folder / "cluster.log", "ab")  # noqa: SIM115 - closed in close()
        self._log = log
        try:
            self.procs.append(
                subprocess.Popen(
                    [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0"]
                    + ["--scheduler-file", file, "--no-dashboard"],
                    env=env,
                    stdout=log,
                    stderr=log,
                )
            )
            deadline = time.monotonic() + 30
            while not file.is_file() and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(0.2)  # the file is written whole before the scheduler serves
            self.address = json.loads(file.read_text())["address"]
            for _ in range(n):
                worker = subprocess.Popen(
                    [DASK, "worker", "--scheduler-file", file, "--nworkers", "1"]
                    + ["--nthreads", "1", "--no-dashboard", "--no-nanny"],
                    env=env,
                    stdout=log,
                    stderr=log,
                )
                self.procs.append(worker)
                self.workers.append(worker)
            from distributed import Client

            with Client(self.address, timeout="20s") as client:
                client.wait_for_workers(n, timeout=30)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self._log.close()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("cluster"))
    try:
        yield c
    finally:
        c.close()


def _same_policy(a: Path, b: Path) -> None:
    assert (a / "policy.npz").read_bytes() == (b / "policy.npz").read_bytes()
    doc_a, doc_b = (json.loads((p / "policy.json").read_text()) for p in (a, b))
    assert without_timing(doc_a) == without_timing(doc_b)


def _train_args(tmp_path: Path) -> list:
    """A short run: a few replay sweeps of a small logged table (a few seconds a seed)."""
    from tests.helpers.rl import write_feature_table, write_role_models

    models = write_role_models(tmp_path / "models", "shooter", l=1)
    data = write_feature_table(tmp_path / "f.parquet", "shooter")
    return ["train", "--models", models, "--role", "shooter", "--env", "log", "--data", data] + [
        "--episodes",
        "10",
        "--checkpoint-every",
        "100",
    ]


def test_identify_train_and_evaluate_on_a_cluster_equal_the_local_run(cli, cluster, tmp_path):
    import pyarrow.parquet as pq

    from tests.stages.test_identify import feature_table
    from vslearn.logs.tables import write_table_atomic

    dask = ["--executor", "dask", "--scheduler", cluster.address]
    table = tmp_path / "t.parquet"
    write_table_atomic(feature_table(1, episodes=1), table)
    identify = ["identify", table, "--lmax", "2", "--nmax", "3"]
    for where, extra in (("local", ["--workers", "1"]), ("dask", dask)):
        code, _, err = cli(*identify, "--out", tmp_path / f"models-{where}", *extra)
        assert code == 0, err
    local = sorted(p.name for p in (tmp_path / "models-local").glob("*.json"))
    assert len(local) == 5
    for name in local:
        assert (tmp_path / "models-local" / name).read_bytes() == (
            tmp_path / "models-dask" / name
        ).read_bytes(), name

    train = _train_args(tmp_path)
    code, out, err = cli(*train, "--seeds", "0,1", "--out", tmp_path / "sweep", *dask, "--json")
    assert code == 0, err
    sweep = json.loads(out)
    assert sweep["seeds"] == [0, 1] and sweep["complete"]
    written = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert written.pop("digest").startswith("sha256:")  # the file's own (docs/formats.md)
    assert sweep == written
    for seed in (0, 1):
        code, _, err = cli(*train, "--seed", seed, "--out", tmp_path / f"single-{seed}")
        assert code == 0, err
        _same_policy(tmp_path / "sweep" / f"seed-{seed}", tmp_path / f"single-{seed}")
        doc = json.loads((tmp_path / "sweep" / f"seed-{seed}" / "policy.json").read_text())
        assert doc["seed"] == seed

    evaluate = ["evaluate", "--trials", "4", "--seed", "2", "--samples", "0"]
    for where, extra in (("local", ["--workers", "1"]), ("dask", dask)):
        code, _, err = cli(*evaluate, "--out", tmp_path / f"ev-{where}", *extra)
        assert code == 0, err
    rows = [
        pq.read_table(tmp_path / f"ev-{w}" / "results.parquet").to_pylist()
        for w in ("local", "dask")
    ]
    assert len(rows[0]) == 4 and rows[0] == rows[1]
    summaries = [
        json.loads((tmp_path / f"ev-{w}" / "summary.json").read_text()) for w in ("local", "dask")
    ]
    assert summaries[0] == summaries[1]


def test_a_worker_killed_mid_run_is_replaced_and_the_result_is_the_same(cli, tmp_path):
    from distributed import Client

    c = Cluster(tmp_path, n=2)
    killed: dict = {}
    try:
        pids = {p.pid for p in c.workers}
        with Client(c.address, timeout="20s") as client:
            worker_pid = client.run(os.getpid)  # worker address -> its process id

            def kill_a_busy_worker():
                """Once a seed has run on a worker for a while, end that worker's process."""
                deadline = time.monotonic() + 60
                while time.monotonic() < deadline and not killed:
                    busy = [w for w, keys in client.processing().items() if keys]
                    if busy:
                        time.sleep(1.0)  # mid-run: the seed has started learning
                        busy = [w for w, keys in client.processing().items() if keys]
                        if busy and worker_pid.get(busy[0]) in pids:
                            killed["pid"] = worker_pid[busy[0]]
                            os.kill(killed["pid"], signal.SIGKILL)
                            return
                    time.sleep(0.1)

            killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
            killer.start()
            train = _train_args(tmp_path)
            dask = ["--executor", "dask", "--scheduler", c.address]
            code, _, err = cli(*train, "--seeds", "0,1", "--out", tmp_path / "sweep", *dask)
            killer.join(timeout=60)
            assert code == 0, err
            assert killed, "no worker was busy to kill"
            assert len(client.scheduler_info()["workers"]) == 1  # the killed one stayed dead
    finally:
        c.close()
    for seed in (0, 1):
        code, _, err = cli(*train, "--seed", seed, "--out", tmp_path / f"single-{seed}")
        assert code == 0, err
        _same_policy(tmp_path / "sweep" / f"seed-{seed}", tmp_path / f"single-{seed}")


def test_ppo_rollouts_on_a_cluster_equal_the_local_run(cli, cluster, tmp_path):
    """train's default learner for the soccer robots in the world (ppo) plays its rollouts
    on the cluster's workers: the policy of one local process, to the bit."""
    from tests.helpers.rl import write_role_models

    models = write_role_models(tmp_path / "models", "shooter", l=1)
    tiny = tmp_path / "tiny.toml"
    tiny.write_text(
        "[train.ppo]\nbatch_episodes = 5\neval_every = 1\neval_episodes = 3\nminibatch = 32\n"
    )
    base = ["train", "--models", models, "--role", "shooter", "--episodes", "10"]
    base += ["--config", tiny, "--seed", "2"]
    dask = ["--executor", "dask", "--scheduler", cluster.address]
    code, _, err = cli(*base, "--out", tmp_path / "dask", *dask)
    assert code == 0, err
    code, _, err = cli(*base, "--out", tmp_path / "local", "--workers", "1")
    assert code == 0, err
    assert json.loads((tmp_path / "dask" / "policy.json").read_text())["learner"] == "ppo"
    _same_policy(tmp_path / "dask", tmp_path / "local")
