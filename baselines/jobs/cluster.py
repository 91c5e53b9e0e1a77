"""Ray for users who outgrow one machine: one session helper for ``compare --ray`` and
``train --ray``.

Ray is optional (the ``ray`` extra). ``address`` is a running cluster's address (what
``ray.init(address=...)`` takes: ``auto``, ``ray://head:10001``, ``host:6379``) or
``"local"``: a Ray of ``cpus`` CPUs started on this machine for the call and shut down
after it. Every node needs this package installed (the tasks import it); each computes,
or reads from its own disk cache, the tables it needs.
"""

from __future__ import annotations

from contextlib import contextmanager


@contextmanager
def ray_session(address: str, cpus: int = 1):
    """Ray, initialised for the block (left as it was if the caller already started it)."""
    if not isinstance(address, str) or not address:
        raise ValueError(f"the Ray address must be a non-empty string or 'local', got "
                         f"{address!r}")
    try:
        import ray
    except ImportError:
        raise ValueError("--ray needs Ray: pip install \".[ray]\"") from None
    started = not ray.is_initialized()
    if started:
        kwargs = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
        try:
            if address == "local":
                ray.init(num_cpus=max(1, int(cpus)), **kwargs)
            else:
                ray.init(address=address, **kwargs)
        except (ConnectionError, ValueError, RuntimeError) as err:
            raise ValueError(f"--ray {address}: cannot reach a Ray cluster there "
                             f"({type(err).__name__}: {err})") from None
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


class QueueTick:
    """``tick(n)`` in a worker process: ``n`` units of progress put on a queue that the
    parent drains (picklable, unlike a callback)."""

    def __init__(self, queue):
        self.queue = queue

    def __call__(self, n: int = 1) -> None:
        self.queue.put(int(n))


def map_jobs(fn, jobs, workers: int = 1, ray: str | None = None, progress=None,
             step: int = 1, ticks: bool = False, on_result=None) -> list:
    """``[fn(*job) for job in jobs]``, in the jobs' order: in this process (``workers`` 1,
    or a single job), over a pool of ``workers`` fresh processes (spawned, so no state is
    shared), or as Ray tasks of one CPU each (``ray``: a cluster's address, or ``"local"``
    for a Ray of ``workers`` CPUs: :func:`ray_session`). ``progress(step)`` as each job
    finishes; with ``ticks`` (not on Ray), ``fn`` takes a keyword ``tick`` and reports its
    own ``step`` units with ``tick(n)`` as it goes (a bar that moves within a job), passed
    on to ``progress`` from the workers. ``on_result(k, value)``, here, as job ``k``
    finishes (what it returned is kept even if a later job fails). ``fn`` must be
    importable by name (a module-level function)."""
    jobs = list(jobs)
    out = [None] * len(jobs)
    ticks = ticks and ray is None and progress is not None

    def done(k, value):
        out[k] = value
        if on_result is not None:
            on_result(k, value)
        if progress is not None and not ticks:
            progress(step)

    if ray is not None:
        with ray_session(ray, workers) as r:
            remote = r.remote(num_cpus=1)(fn)
            refs = [remote.remote(*job) for job in jobs]
            where = {ref: k for k, ref in enumerate(refs)}
            pending = list(refs)
            while pending:
                finished, pending = r.wait(pending, num_returns=1)
                for ref in finished:
                    done(where[ref], r.get(ref))
        return out
    if workers <= 1 or len(jobs) <= 1:
        extra = {"tick": progress} if ticks else {}
        for k, job in enumerate(jobs):
            done(k, fn(*job, **extra))
        return out
    import multiprocessing
    import threading
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx)
    manager = drain = None
    extra = {}
    if ticks:
        manager = ctx.Manager()
        queue = manager.Queue()
        extra = {"tick": QueueTick(queue)}

        def pass_on():
            while (n := queue.get()) is not None:
                progress(n)
        drain = threading.Thread(target=pass_on, daemon=True)
        drain.start()
    try:
        futures = {pool.submit(fn, *job, **extra): k for k, job in enumerate(jobs)}
        for f in as_completed(futures):
            done(futures[f], f.result())
    except BaseException:
        # Interrupted (Ctrl-C, SIGTERM) or failed: the workers go too, not only the
        # queue (a pool's shutdown waits for the jobs they are running).
        workers_now = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in workers_now:
            p.terminate()
        for p in workers_now:
            p.join(5)
        raise
    finally:
        if manager is not None:
            queue.put(None)                      # after every worker's ticks
            drain.join(5)
            manager.shutdown()
    pool.shutdown()
    return out
