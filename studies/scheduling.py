"""Run independent tasks in this process, in spawned worker processes, or on a Dask cluster.

The studies (:mod:`studies.sweep`, :mod:`studies.tune`) evaluate many configurations of one
model on one clip. :func:`run_tasks` sends the large shared data (the clip, reference arrays) once
per worker and the tasks as small items:

- ``jobs=1``: in this process, in order;
- ``jobs=N``: ``N`` spawned processes (spawn, not fork: numba and threads do not survive a fork
  reliably); the payload goes through the process initialiser;
- ``scheduler="tcp://host:port"`` or a ``dask.distributed.Client``: the payload is scattered to
  every worker once (``broadcast=True``).

``fn(payload, item)`` must be a module-level function (or a ``functools.partial`` of one) so that
worker processes can import it. Results come back in item order whichever way they were computed.
"""

from emdfx_base.errors import ParameterError

__all__ = ["run_tasks", "worker_payload", "check_dask"]

_WORKER = {}


def worker_payload():
    """The payload of the current worker process (empty in the main process)."""
    return _WORKER


def check_dask(flag="--scheduler"):
    """Raise a ParameterError naming ``flag`` when dask.distributed is not installed (before any work)."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError as exc:
        raise ParameterError(f"{flag} needs dask.distributed (pip install 'emdfx[sweep]'): {exc}") from None


def _init_worker(payload):
    _WORKER.clear()
    _WORKER.update(payload)


def _process_task(fn, item):
    return fn(_WORKER, item)


def _dask_task(fn, item, payload):
    return fn(payload, item)


def _run_serial(fn, items, payload, on_result):
    out = {}
    for i, item in enumerate(items):
        out[i] = fn(payload, item)
        on_result(i, out[i])
    return out


def _run_processes(fn, items, payload, jobs, on_result):
    import concurrent.futures
    import multiprocessing
    ctx = multiprocessing.get_context("spawn")
    out = {}
    with concurrent.futures.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                                                initargs=(payload,)) as pool:
        futures = {pool.submit(_process_task, fn, item): i for i, item in enumerate(items)}
        for fut in concurrent.futures.as_completed(futures):
            i = futures[fut]
            out[i] = fut.result()
            on_result(i, out[i])
    return out


def _run_dask(fn, items, payload, scheduler, on_result):
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:
        raise ParameterError(f"a Dask scheduler needs dask.distributed (pip install 'emdfx[sweep]'): {exc}") from None
    own = isinstance(scheduler, str)
    if own:
        try:
            client = Client(scheduler, timeout="20s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ParameterError(f"scheduler {scheduler}: cannot connect ({exc})") from None
    else:
        client = scheduler
    try:
        # hash=False: a fresh key per call, so a later call never races the release of an earlier one
        [shared] = client.scatter([payload], broadcast=True, hash=False)
        futures = {client.submit(_dask_task, fn, item, shared, pure=False): i for i, item in enumerate(items)}
        out = {}
        for fut in as_completed(list(futures), loop=client.loop):
            i = futures[fut]
            out[i] = fut.result()
            on_result(i, out[i])
        return out
    finally:
        if own:
            client.close()


def run_tasks(fn, items, payload, *, jobs=1, scheduler=None, on_result=None):
    """``[fn(payload, item) for item in items]``, computed serially, in processes or on Dask.

    Parameters
    ----------
    fn : callable
        ``fn(payload, item) -> result``, module level (picklable).
    items : sequence
        Small, picklable task descriptions (TOML text, dicts of parameters).
    payload : dict
        Shared read-only data, sent once per worker.
    jobs : int
        Worker processes (1: in this process); ignored with ``scheduler``.
    scheduler : str or dask.distributed.Client, optional
        Dask scheduler address or client.
    on_result : callable, optional
        ``on_result(index, result)`` as each task completes (in completion order): progress.

    Returns
    -------
    list
        The results in item order.
    """
    items = list(items)
    if not items:
        return []
    on_result = on_result or (lambda i, r: None)
    if scheduler is not None:
        out = _run_dask(fn, items, payload, scheduler, on_result)
    elif jobs > 1:
        out = _run_processes(fn, items, payload, min(jobs, len(items)), on_result)
    else:
        out = _run_serial(fn, items, payload, on_result)
    return [out[i] for i in range(len(items))]
