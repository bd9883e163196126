"""The Ray backend of the dataset driver (``ifg-warp dataset --backend ray``): every pending unit is a Ray task
running :func:`~ifg_warp.dataset.work.compute_unit` on a worker, which hands the shard back; the driver alone writes
the shards and the manifest, as the results arrive (:func:`run_units`).

A task holds ``RayCfg.gpus_per_task`` GPUs where the cluster has GPUs (one by default) and computes on ``cuda:0`` of
the ``CUDA_VISIBLE_DEVICES`` that Ray gives it, or ``RayCfg.cpus_per_task`` CPUs and the Warp CPU device otherwise.
A unit that raises in a worker is failed with its error line, as in the local backend; a worker process that dies
(a crash, a lost node) is run again ``max_retries`` times and then failed with the Ray error (stage ``worker``).

Ray is an optional dependency (``pip install "ifg-warp[ray]"``), imported only when the backend runs.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass

from ..config_io import Checks, ConfigIO
from .config import DatasetCfgError, DatasetError
from .units import Unit

#: how long a cluster address may take to accept a connection before the run stops [s]
CONNECT_TIMEOUT_S = 10.0
#: environment variables of the driver that the workers get too (when set): the Warp kernel cache, the package's
#: caches, kernel bundle and hooks
FORWARDED_ENV_PREFIXES = ("WARP_", "IFG_WARP_")


class RayBackendError(DatasetError):
    """The Ray backend cannot run: Ray is not installed, the cluster cannot be reached, or it lacks the resources a
    task asks for."""


@dataclass
class RayCfg(ConfigIO):
    """Where and how the Ray backend runs the units (not part of the dataset: the shards are those of the local
    backend).

    Attributes:
        address: the Ray cluster to connect to: ``auto`` (``$RAY_ADDRESS``, else the cluster that ``ray start`` made on
            this machine), ``HOST:PORT`` (the head node's GCS, 6379 by default) or ``ray://HOST:10001`` (Ray Client);
            None starts a local Ray instance for the run and shuts it down at the end.
        num_cpus: CPUs of the local Ray instance (None: all of the machine's); only without ``address``.
        cpus_per_task: CPUs each task holds (Warp's CPU kernels run on one thread) [CPUs].
        gpus_per_task: GPUs each task holds; None: 1 when the cluster has GPUs and the config's device is not ``cpu``,
            else 0 (CPU tasks); a fraction shares a GPU between tasks [GPUs].
        max_retries: times a unit whose worker process died (a crash, a lost node) runs again before it is failed.
    """

    address: str | None = None
    num_cpus: int | None = None
    cpus_per_task: float = 1.0
    gpus_per_task: float | None = None
    max_retries: int = 1

    error_type = DatasetCfgError

    def __post_init__(self) -> None:
        c = Checks(self)
        if self.address is not None:
            c.text("address")
        c.integer("num_cpus", lo=1, optional=True)
        if self.address is not None and self.num_cpus is not None:
            c.fail("num_cpus", self.num_cpus, "None with an address (it sizes a local Ray instance; a cluster "
                                              "has its own CPUs)")
        c.positive("cpus_per_task")
        c.number("gpus_per_task", lo=0, optional=True)
        c.integer("max_retries", lo=0)


def import_ray():
    """The ``ray`` module; a :class:`RayBackendError` saying how to install it when it is missing."""
    try:
        import ray
    except ImportError as e:
        raise RayBackendError('the ray backend needs Ray: pip install "ifg-warp[ray]"') from e
    return ray


def check_reachable(address: str) -> None:
    """A ``HOST:PORT`` or ``ray://HOST:PORT`` address that accepts a TCP connection within
    :data:`CONNECT_TIMEOUT_S`; a :class:`RayBackendError` otherwise (Ray itself would wait for minutes)."""
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        if "://" in address:
            raise RayBackendError(f"Ray address {address!r} is not ray://HOST:PORT")
        return  # "auto" and other names Ray resolves itself
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise RayBackendError(f"cannot connect to the Ray cluster at {address!r}: {e.strerror or e}") from e


def connect(rcfg: RayCfg):
    """Ray, connected: this process's connection when it has one, else the cluster at ``rcfg.address``, else a new
    local instance. Returns ``(ray, started)``; ``started`` says that this call connected (the caller shuts it
    down)."""
    ray = import_ray()
    if rcfg.address is not None:
        check_reachable(rcfg.address)
    if ray.is_initialized():
        return ray, False
    # the workers' own output stays in Ray's log folder (/tmp/ray/session_latest/logs): the unit errors are recorded
    kw = dict(include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
    try:
        if rcfg.address is None:
            ray.init(address="local", num_cpus=rcfg.num_cpus, **kw)
        else:
            ray.init(address=rcfg.address, **kw)
    except (ConnectionError, ValueError, RuntimeError, TimeoutError) as e:
        where = ("start a local Ray instance" if rcfg.address is None
                 else f"connect to the Ray cluster at {rcfg.address!r}")
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise RayBackendError(f"cannot {where}: {msg}") from e
    return ray, True


def task_gpus(rcfg: RayCfg, device: str | None, cluster_gpus: float) -> float:
    """GPUs per task for the config's ``device`` on a cluster of ``cluster_gpus`` GPUs; a :class:`RayBackendError`
    when they contradict each other."""
    want_cpu = device == "cpu"
    want_gpu = device is not None and device.startswith("cuda")
    gpus = rcfg.gpus_per_task
    if gpus is None:
        gpus = 1.0 if cluster_gpus > 0 and not want_cpu else 0.0
    if want_gpu and gpus == 0:
        why = "the Ray cluster has no GPUs" if cluster_gpus == 0 else "RayCfg.gpus_per_task is 0"
        raise RayBackendError(f"device {device!r} needs GPU tasks but {why}; run with device cpu")
    if want_cpu and gpus > 0:
        raise RayBackendError(f"device 'cpu' with RayCfg.gpus_per_task={gpus:g}: give one or the other")
    if gpus > cluster_gpus:
        raise RayBackendError(f"RayCfg.gpus_per_task={gpus:g} but the Ray cluster has {cluster_gpus:g} GPUs")
    return gpus


def forwarded_env() -> dict[str, str]:
    """The driver's environment variables the workers get (:data:`FORWARDED_ENV_PREFIXES`): a worker uses the same
    Warp kernel cache (``WARP_CACHE_PATH``) and package settings as the driver, also on a cluster started elsewhere."""
    return {k: v for k, v in os.environ.items() if k.startswith(FORWARDED_ENV_PREFIXES)}


def unit_task(cfg, unit: Unit, gpu: bool) -> tuple[object, str | None]:
    """One unit on a Ray worker: ``(shard, None)``, or ``(None, error line)`` when it raises (the line the local
    backend records). A GPU task makes its GPUs the process's only CUDA devices before Warp starts and computes on
    ``cuda:0``."""
    from .work import compute_unit, error_line

    if gpu:
        import ray

        os.environ["CUDA_VISIBLE_DEVICES"] = ",".join(str(i) for i in ray.get_gpu_ids())
    try:
        return compute_unit(cfg, unit, "cuda:0" if gpu else "cpu"), None
    except Exception as e:  # the unit fails, the run goes on
        return None, error_line(e)


def sigterm_exits():
    """Make SIGTERM end this process through ``SystemExit(143)`` (clean-up runs: the tasks in flight are cancelled,
    Ray is shut down) rather than Ray's handler, which aborts; returns the handler it replaced (None off the main
    thread, where nothing changes, and where that handler was not Python's: the new one then stays)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise SystemExit(128 + signum)

    return signal.signal(signal.SIGTERM, handler)


def ray_error_line(e: BaseException) -> str:
    """A Ray error of a task (a dead worker, a lost node) as one line, stage ``worker``."""
    text = " ".join(str(e).split("\n")[0].split())
    return f"worker: {type(e).__name__}: {text}" if text else f"worker: {type(e).__name__}"


class RayRunner:
    """The Ray backend of one run: connected (and the task resources checked) on construction, so that a cluster
    that cannot be reached stops the run before anything is written; :meth:`run` runs the units, :meth:`close`
    shuts down what the constructor started."""

    def __init__(self, cfg, rcfg: RayCfg):
        self.cfg, self.rcfg = cfg, rcfg
        self.ray, self.started = connect(rcfg)
        try:
            self.resources = self.ray.cluster_resources()
            self.gpus = task_gpus(rcfg, cfg.device, float(self.resources.get("GPU", 0)))
        except BaseException:
            self.close()
            raise

    def run(self, units: list[Unit], finish: Callable) -> dict:
        """Run ``units`` as Ray tasks and call ``finish(unit, shard, error)`` for each as its result arrives
        (``shard`` None and ``error`` its line for a failed unit). Returns what ran where (backend, address, task
        device and resources, the cluster's nodes, CPUs and GPUs). Interrupted (Ctrl-C, SIGTERM), it cancels the
        tasks in flight; what ``finish`` wrote stays."""
        ray, rcfg, gpus = self.ray, self.rcfg, self.gpus
        refs: dict = {}
        previous = sigterm_exits()
        try:
            if units:
                task = ray.remote(unit_task).options(**self.task_options())
                cfg_ref = ray.put(self.cfg)
                refs = {task.remote(cfg_ref, u, gpus > 0): u for u in units}
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                u = refs.pop(ready[0])
                try:
                    shard, error = ray.get(ready[0])
                except ray.exceptions.RayError as e:  # the worker died, the node was lost, ...
                    shard, error = None, ray_error_line(e)
                finish(u, shard, error)
        finally:
            for ref in refs:  # interrupted: stop what is still running
                ray.cancel(ref, force=True)
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
        nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
        res = self.resources
        return {"backend": "ray", "address": rcfg.address, "device": "cuda:0" if gpus > 0 else "cpu",
                "cpus_per_task": rcfg.cpus_per_task, "gpus_per_task": gpus,
                "cluster": {"nodes": nodes, "CPU": res.get("CPU", 0), "GPU": res.get("GPU", 0)}}

    def task_options(self) -> dict:
        """The Ray options of a unit's task: its CPUs and GPUs, the retries of a dead worker, and the driver's
        forwarded environment (:func:`forwarded_env`) as the task's ``runtime_env``."""
        opts = dict(num_cpus=self.rcfg.cpus_per_task, num_gpus=self.gpus, max_retries=self.rcfg.max_retries,
                    runtime_env={"env_vars": forwarded_env()})
        if self.gpus > 0:
            opts["max_calls"] = 1  # a fresh process per GPU task: CUDA starts after CUDA_VISIBLE_DEVICES is set
        return opts

    def close(self) -> None:
        """Shut down the Ray connection or instance the constructor started (none when this process had one)."""
        if self.started:
            self.ray.shutdown()
            self.started = False
