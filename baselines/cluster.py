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
