"""
The local backends of ``quadgrasp batch``: each runs the jobs, yields (job, records, node).

``run_inline`` runs them in this process, ``PoolBackend`` on a forkserver process pool (one job
per object); ``node`` is None for both (``cli_batch_ray.RayBackend`` names its Ray nodes).
``close(now)`` stops a backend, at once on an interrupt.
"""

import signal

from quadgrasp_ros.cli_batch_job import job_failure, run_job


def _ignore_sigint():
    """Make a pool worker ignore SIGINT: the driver alone decides what an interrupt stops."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_inline(jobs):
    """Run the jobs one after the other in this process; yield (job, records, None)."""
    for job in jobs:
        yield job, run_job(job), None


class PoolBackend:
    """A forkserver process pool; ``close(now)`` terminates the workers on an interrupt."""

    def __init__(self, workers):
        import concurrent.futures
        import multiprocessing
        self.executor = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context('forkserver'),
            initializer=_ignore_sigint)

    def run(self, jobs):
        """Submit every job; yield (job, records, None) as they finish."""
        import concurrent.futures
        futures = {self.executor.submit(run_job, job): job for job in jobs}
        for future in concurrent.futures.as_completed(futures):
            job = futures.pop(future)
            try:
                records = future.result()
            except Exception as error:  # a worker died (out of memory, a crash)
                records = job_failure(job, f'worker failed: {type(error).__name__}: {error}')
            yield job, records, None

    def close(self, now=False):
        """Shut the pool down; ``now``: terminate the running workers first."""
        if now:
            # Running jobs are abandoned: their records are not written, the rerun redoes them.
            for process in list(getattr(self.executor, '_processes', {}).values()):
                process.terminate()
        self.executor.shutdown(wait=not now, cancel_futures=True)
