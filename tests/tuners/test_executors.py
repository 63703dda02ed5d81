"""FlightObjective and the executors: identical results everywhere, retries, recorded flight errors; Ray on
its own local instance and on a multi-node cluster on this machine (a head and two worker nodes, with
``ray.cluster_utils.Cluster``): flights run on both worker nodes, and a worker node killed mid-run costs
no flight and no generation."""

from __future__ import annotations

import itertools
import os
import pickle
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from quadmpc_env import DEFAULT_PARAMS, encode, fly_batch
from tests.tuners.analytic import Flaky, sphere
from tuners import FlightObjective, SerialExecutor, make_executor, make_tuner, tune
from tuners import objective as objective_module
from tuners.errors import EvaluationError, InvalidOption, UnknownName, UnknownOption
from tuners.executors import ProcessExecutor, split_batch

SHORT = {"duration": 3.0}  # 300 control steps: fast flights, same code path


def comparable(result) -> dict:
    d = result.to_dict()
    d.pop("wall_time")
    d.pop("executor")
    return d


@pytest.fixture(scope="module")
def short_objective() -> FlightObjective:
    return FlightObjective("spiral", **SHORT)


#: Worker nodes of the test cluster: one CPU and the smallest object store each (the head has no CPU, so
#: every task runs on a worker node).
NODE = {"num_cpus": 1, "object_store_memory": 100 * 2**20}
#: The head notices a dead node after ~1.5 s instead of Ray's default ~15 s (test speed only; a real
#: cluster keeps the defaults).
FAST_FAILURE_DETECTION = {
    "health_check_initial_delay_ms": 0,
    "health_check_period_ms": 500,
    "health_check_failure_threshold": 3,
}


@pytest.fixture(scope="module")
def ray_cluster():
    """A Ray cluster of three nodes on this machine (head + two workers), this process its driver."""
    ray = pytest.importorskip("ray", reason="the ray extra is not installed")
    from ray.cluster_utils import Cluster

    assert not ray.is_initialized()
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 0, "_system_config": FAST_FAILURE_DETECTION},
        enable_token_auth=False,
    )
    try:
        workers = [cluster.add_node(**NODE) for _ in range(2)]
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, include_dashboard=False, log_to_driver=False)
        yield cluster, workers
    finally:
        ray.shutdown()
        cluster.shutdown()


class NodeProbe:
    """A :class:`FlightObjective` whose tasks mark their start in ``folder`` (``<node id>-<pid>-<ns>``) and
    wait ``delay`` seconds before flying (long enough to be in flight when a node is killed)."""

    def __init__(self, inner: FlightObjective, folder: Path, delay: float) -> None:
        self.inner, self.folder, self.delay = inner, str(folder), delay

    def for_worker(self) -> NodeProbe:
        return NodeProbe(self.inner.for_worker(), Path(self.folder), self.delay)

    def describe(self) -> dict:
        return self.inner.describe()

    def physical(self, vector):
        return self.inner.physical(vector)

    def evaluate(self, X):
        import ray

        node = ray.get_runtime_context().get_node_id()
        (Path(self.folder) / f"{node}-{os.getpid()}-{time.time_ns()}").touch()
        time.sleep(self.delay)
        return self.inner.evaluate(X)


class HelperProbe(NodeProbe):
    """A :class:`FlightObjective` whose tasks record whether a cold compile there could start the compile helper
    (``quadmpc_env._compile_helper``): a file ``<pid>-<enabled>`` per task in ``folder``."""

    def for_worker(self) -> HelperProbe:
        return HelperProbe(self.inner.for_worker(), Path(self.folder), self.delay)

    def evaluate(self, X):
        from quadmpc_env import _compile_helper

        (Path(self.folder) / f"{os.getpid()}-{_compile_helper.enabled()}").touch()
        return self.inner.evaluate(X)


def _helper_states(folder: Path) -> set[str]:
    return {p.name.split("-", 1)[1] for p in folder.iterdir()}


def test_pool_workers_never_start_a_compile_helper(short_objective, tmp_path, monkeypatch):
    """A worker of a process pool shares the cores with the others: its cold compile stays on one."""
    monkeypatch.delenv("QUADMPC_COMPILE_HELPER", raising=False)
    X = np.random.default_rng(1).uniform(-1, 1, (4, 28))
    with ProcessExecutor(workers=2) as ex:
        ex.evaluate(HelperProbe(short_objective, tmp_path, 0.0), X)
    assert _helper_states(tmp_path) == {"False"}


def test_split_batch():
    for n in (1, 5, 25, 26):
        for parts in (1, 2, 3, 7, 100):
            chunks = split_batch(n, parts)
            sizes = [c.stop - c.start for c in chunks]
            assert sum(sizes) == n and min(sizes) >= 1 and max(sizes) - min(sizes) <= 1
            assert chunks[0].start == 0 and all(a.stop == b.start for a, b in itertools.pairwise(chunks))


def test_flight_objective_matches_fly_batch(short_objective):
    X = np.vstack([encode(DEFAULT_PARAMS), np.random.default_rng(0).uniform(-1, 1, (5, 28))])
    ev = short_objective.evaluate(X)
    ref = fly_batch(X, "spiral", duration=3.0)
    np.testing.assert_array_equal(ev.fitness, ref.fitness)
    np.testing.assert_array_equal(short_objective(X), ref.fitness)
    assert len(ev.metrics) == 6 and ev.metrics[0]["crashed"] is False and not ev.errors
    assert ev.metrics[0]["sample_period"] == short_objective.config.sample_period
    assert short_objective.describe()["trajectory"] == "spiral"
    assert short_objective.describe()["config"]["duration"] == 3.0
    worker = short_objective.for_worker()
    assert worker.parallel is False and np.array_equal(worker(X), ev.fitness)
    flight = short_objective.flight(X[0])
    assert flight.fitness == pytest.approx(ev.fitness[0], rel=1e-12)  # fly() records; same flight


def test_flight_objective_is_picklable_and_validates(short_objective):
    back = pickle.loads(pickle.dumps(short_objective))
    assert back.describe() == short_objective.describe()
    with pytest.raises(UnknownName):
        FlightObjective("spirl")
    with pytest.raises(ValueError):
        FlightObjective("spiral", dt=-1.0)
    with pytest.raises(EvaluationError):
        short_objective.evaluate(np.zeros((2, 27)))
    assert FlightObjective("spiral", engine="osqp").config.engine == "osqp"


def test_flights_that_raise_are_recorded_not_fatal(monkeypatch, short_objective):
    real = objective_module.fly_batch

    def sometimes_broken(A, *args, **kwargs):
        if np.any(A[:, 0] == 0.5):
            raise FloatingPointError("solver blew up")
        return real(A, *args, **kwargs)

    monkeypatch.setattr(objective_module, "fly_batch", sometimes_broken)
    X = np.random.default_rng(1).uniform(-1, 1, (4, 28))
    X[2, 0] = 0.5
    ev = short_objective.evaluate(X)
    assert [r for r, _ in ev.errors] == [2]
    assert "FloatingPointError: solver blew up" in ev.errors[0][1]
    assert ev.fitness[2] == short_objective.error_penalty
    assert ev.metrics[2]["error"] == ev.errors[0][1]
    ok = real(X[[0, 1, 3]], "spiral", short_objective.config).fitness
    np.testing.assert_array_equal(ev.fitness[[0, 1, 3]], ok)
    # worse than any flight that ran, crashed ones included
    assert short_objective.error_penalty >= max(real(X[[0, 1, 3]], "spiral", short_objective.config).fitness)
    # and the run loop records them
    tuner = make_tuner("fixed", vector=X[2])
    r = tune(tuner, short_objective, 1)
    assert r.failure_count == 1 and r.failures[0]["evaluation"] == 0 and "solver blew up" in r.failures[0]["error"]


def test_ray_starts_and_stops_its_own_local_instance(short_objective, tmp_path):
    """Without a cluster (``address=None``, Ray not initialized) the executor starts a local instance of
    ``workers`` CPUs and shuts it down on close; the result is the serial one. (Runs before the cluster.)"""
    ray = pytest.importorskip("ray", reason="the ray extra is not installed")
    assert not ray.is_initialized()
    with SerialExecutor() as ex:
        serial = comparable(tune(make_tuner("coop-pso", seed=3, swarm_size=5), short_objective, 20, ex))
    with make_executor("ray", workers=2) as ex:
        local = comparable(tune(make_tuner("coop-pso", seed=3, swarm_size=5), short_objective, 20, ex))
        assert ray.is_initialized() and ray.cluster_resources()["CPU"] == 2 and len(ex.nodes) == 1
        # a Ray worker is no multiprocessing child, but shares its node's cores too: no compile helper there
        ex.evaluate(HelperProbe(short_objective, tmp_path, 0.0), np.zeros((2, 28)))
        assert _helper_states(tmp_path) == {"False"}
    assert not ray.is_initialized()
    assert local == serial


def test_serial_process_and_ray_cluster_give_identical_results(short_objective, ray_cluster):
    """The same seeded COOP-PSO run on real (short) flights through every executor; on the cluster the
    flights run on both worker nodes (the node id of every task is recorded)."""
    ray = pytest.importorskip("ray")
    cluster, workers = ray_cluster
    results = {}
    for name, opts in (("serial", {}), ("process", {"workers": 2}), ("ray", {"workers": 4})):
        with make_executor(name, **opts) as ex:
            results[name] = comparable(tune(make_tuner("coop-pso", seed=3, swarm_size=5), short_objective, 38, ex))
            if name == "ray":
                nodes = dict(ex.nodes)
    assert ray.is_initialized()  # the executor leaves alone an instance it did not start
    assert results["serial"] == results["process"] == results["ray"]
    assert results["serial"]["evaluations"] == 38 and results["serial"]["best_metrics"] is not None
    assert set(nodes) == {w.node_id for w in workers}, nodes  # both worker nodes flew; the head has no CPU


def test_ray_cluster_survives_losing_a_worker_node(short_objective, ray_cluster, tmp_path):
    """A third worker node joins, runs tasks, and is killed (all its processes, no graceful stop) while its
    tasks fly: their chunks are flown again on the two other nodes, and the run ends with the serial
    result, every generation in its history."""
    cluster, workers = ray_cluster
    with SerialExecutor() as ex:
        serial = comparable(tune(make_tuner("coop-pso", seed=3, swarm_size=5), short_objective, 40, ex))
    doomed = cluster.add_node(**NODE)
    cluster.wait_for_nodes()
    probe = NodeProbe(short_objective, tmp_path, delay=0.5)
    killed = threading.Event()

    def kill_when_busy() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            started = [m for m in os.listdir(tmp_path) if m.startswith(doomed.node_id)]
            if len(started) >= 2:  # its second task is in flight: a batch has gone through it already
                cluster.remove_node(doomed, allow_graceful=False)
                killed.set()
                return
            time.sleep(0.01)

    killer = threading.Thread(target=kill_when_busy)
    killer.start()
    with make_executor("ray", workers=3, retries=2) as ex:
        lost = comparable(tune(make_tuner("coop-pso", seed=3, swarm_size=5), probe, 40, ex))
        nodes, retried = dict(ex.nodes), ex.retried
    killer.join()
    assert killed.is_set()
    assert lost == serial  # same fitness values, best, history (no generation lost), evaluations
    assert retried >= 1  # the task in flight on the killed node was flown again
    assert {w.node_id for w in workers} <= set(nodes) and nodes.get(doomed.node_id, 0) >= 1


@pytest.mark.parametrize("name", ["serial", "process"])
def test_a_failed_task_is_retried(name, tmp_path):
    flaky = Flaky(tmp_path / "count", failures=2)
    X = np.random.default_rng(0).uniform(-1, 1, (3, 28))
    opts = {"workers": 1} if name == "process" else {}
    with make_executor(name, retries=2, **opts) as ex:
        ev = ex.evaluate(flaky, X)
    np.testing.assert_array_equal(ev.fitness, sphere(X))
    (tmp_path / "count").unlink()
    with make_executor(name, retries=1, **opts) as ex, pytest.raises(EvaluationError, match="flaky failure 2"):
        ex.evaluate(Flaky(tmp_path / "count", failures=2), X)


def test_ray_retries_a_failed_task(tmp_path, ray_cluster):
    with make_executor("ray", workers=2, retries=1) as ex:
        ev = ex.evaluate(Flaky(tmp_path / "count", failures=1), np.zeros((4, 28)))
    np.testing.assert_array_equal(ev.fitness, sphere(np.zeros((4, 28))))


def test_bad_objective_output_is_an_evaluation_error():
    with SerialExecutor(retries=0) as ex:
        with pytest.raises(EvaluationError, match="shape"):
            ex.evaluate(lambda X: np.zeros(len(X) + 1), np.zeros((2, 28)))
        with pytest.raises(EvaluationError, match="finite"):
            ex.evaluate(lambda X: np.full(len(X), np.nan), np.zeros((2, 28)))


def test_make_executor():
    assert make_executor("serial").name == "serial"
    ex = make_executor("process", workers=None, chunk_size=3)
    assert ex.workers >= 1 and ex._chunks(10) == split_batch(10, 4)
    ex.close()
    with pytest.raises(UnknownName, match="did you mean 'process'"):
        make_executor("proces")
    with pytest.raises(UnknownOption):
        make_executor("serial", workers=2)
    with pytest.raises(InvalidOption):
        ProcessExecutor(workers=0)
    with pytest.raises(InvalidOption):
        SerialExecutor(retries=-1)
