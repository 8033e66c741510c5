"""Ray backend for ``multiprox sweep --backend ray``: every run is one Ray task.

Optional dependency (``pip install "multiprox[ray]"``); Ray is imported only when this backend is
used. On a cluster::

    ray start --head                          # on the head node
    ray start --address HEAD_IP:6379          # on every worker node
    multiprox sweep configs/experiments/table1.yaml --backend ray --address auto

Without ``--address`` a local Ray instance is started for the sweep (and shut down after it).
Each task requests the CPUs and GPUs given by the experiment's ``resources`` section
(``num_cpus``, default 1; ``num_gpus``, default ``auto``: 1 when the run's ``train.device`` is
``cuda``, or ``auto`` on a cluster with GPUs, else 0; ``memory_gb``; ``max_retries``, default 1:
a task whose worker or node dies is retried, and the retry resumes from the run's checkpoint).
Every node must have multiprox installed and see the sweep folder at the same path (a shared
filesystem): the task trains into and evaluates from the run folder, and the driver reads the
folders to skip finished work.
"""

from __future__ import annotations

import sys
from collections.abc import Callable


def import_ray():
    try:
        import ray
    except ImportError as e:
        raise RuntimeError(
            'the Ray backend needs Ray: pip install "multiprox[ray]" (or '
            'pip install "ray[default]"), or use --backend local'
        ) from e
    return ray


def task_options(task: dict, resources: dict, cluster: dict) -> dict:
    """Ray ``.options(...)`` for one run from the experiment's ``resources`` and the run's
    ``train.device``; ``cluster`` is ``ray.cluster_resources()``."""
    device = task["config"]["train"]["device"]
    gpus = resources.get("num_gpus", "auto")
    if gpus in (None, "auto"):
        if device == "cuda":
            gpus = 1
        elif device == "auto":
            gpus = 1 if cluster.get("GPU", 0) >= 1 else 0
        else:
            gpus = 0
    elif device == "cuda" and gpus == 0:
        raise RuntimeError(f"run {task['name']}: train.device is 'cuda' but resources.num_gpus is 0")
    opts = {
        "num_cpus": resources.get("num_cpus", 1),
        "num_gpus": gpus,
        "max_retries": resources.get("max_retries", 1),
        "name": f"multiprox-sweep:{task['name']}",
    }
    if resources.get("memory_gb"):
        opts["memory"] = int(resources["memory_gb"] * 2**30)
    return opts


def _check_fits(opts: dict, cluster: dict, name: str, local: bool) -> None:
    short = []
    for key, have in (("num_cpus", cluster.get("CPU", 0)), ("num_gpus", cluster.get("GPU", 0))):
        if opts[key] and opts[key] > have:
            short.append(f"{key}={opts[key]} but the cluster has {have:g}")
    if short:
        msg = (
            f"run {name} asks for more than the Ray cluster offers ({'; '.join(short)}); "
            "lower the experiment's resources, or --set train.device=cpu"
        )
        if local:
            raise RuntimeError(msg)  # a local instance never grows: the task would wait forever
        print(f"multiprox sweep: warning: {msg} (waiting for the autoscaler)", file=sys.stderr)


def run_ray(
    tasks: list[dict],
    on_result: Callable[[dict, dict], None],
    execute_run: Callable[[dict], dict],
    failed_result: Callable[[dict, str, BaseException], dict],
    address: str | None = None,
    resources: dict | None = None,
    num_cpus: int | None = None,
    on_start: Callable[..., None] | None = None,
) -> None:
    """Run ``execute_run(task)`` (the sweep's :func:`multiprox.experiments.sweep.execute_run`,
    passed in, so this module does not import the sweep) for every task as a Ray task and call
    ``on_result(task, result)`` as each finishes (in completion order). A task that Ray reports as
    failed (worker crash after its retries, cancelled, ...) becomes ``failed_result(task, "ray",
    exc)``; the others go on."""
    ray = import_ray()

    resources = dict(resources or {})
    started = False
    if not ray.is_initialized():
        kw = {
            "include_dashboard": False,
            "ignore_reinit_error": True,
            "log_to_driver": True,
            "logging_level": "WARNING",
        }
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=num_cpus, **kw)
            started = True
    try:
        cluster = ray.cluster_resources()
        local = started
        remote = ray.remote(execute_run)
        pending = {}
        for t in tasks:
            opts = task_options(t, resources, cluster)
            _check_fits(opts, cluster, t["name"], local)
            pending[remote.options(**opts).remote(t)] = t
            if on_start:
                on_start(t, "submitted")
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                t = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except Exception as e:  # noqa: BLE001 -- RayTaskError, WorkerCrashedError, ...
                    res = failed_result(t, "ray", e)
                on_result(t, res)
    finally:
        if started:
            ray.shutdown()
