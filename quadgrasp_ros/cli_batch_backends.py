"""
The backends of ``quadgrasp batch``: each runs the jobs and yields (job, records) as they finish.

``run_inline`` runs them in this process, ``PoolBackend`` on a forkserver process pool (one job
per object) and ``RayBackend`` as Ray tasks; ``close(now)`` stops a backend, at once on an
interrupt.
"""

import signal

from quadgrasp_ros.cli_batch_job import job_failure, run_job
from quadgrasp_ros.cli_io import CliError


def _ignore_sigint():
    """Make a pool worker ignore SIGINT: the driver alone decides what an interrupt stops."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_inline(jobs):
    """Run the jobs one after the other in this process; yield (job, records)."""
    for job in jobs:
        yield job, run_job(job)


class PoolBackend:
    """A forkserver process pool; ``close(now)`` terminates the workers on an interrupt."""

    def __init__(self, workers):
        import concurrent.futures
        import multiprocessing
        self.executor = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context('forkserver'),
            initializer=_ignore_sigint)

    def run(self, jobs):
        """Submit every job; yield (job, records) as they finish."""
        import concurrent.futures
        futures = {self.executor.submit(run_job, job): job for job in jobs}
        for future in concurrent.futures.as_completed(futures):
            job = futures.pop(future)
            try:
                records = future.result()
            except Exception as error:  # a worker died (out of memory, a crash)
                records = job_failure(job, f'worker failed: {type(error).__name__}: {error}')
            yield job, records

    def close(self, now=False):
        """Shut the pool down; ``now``: terminate the running workers first."""
        if now:
            # Running jobs are abandoned: their records are not written, the rerun redoes them.
            for process in list(getattr(self.executor, '_processes', {}).values()):
                process.terminate()
        self.executor.shutdown(wait=not now, cancel_futures=True)


class RayBackend:
    """One Ray task per job (one object and all its grippers to plan, as in the pool)."""

    def __init__(self, workers, address):
        try:
            import ray
        except ImportError as error:
            raise CliError('--backend ray needs the ray package: pip install ray==2.61.0 '
                           f'({error})') from error
        self.ray = ray
        self.owned = not ray.is_initialized()
        if self.owned:
            options = {'include_dashboard': False, 'log_to_driver': False}
            if address:
                options['address'] = address
            else:
                options['num_cpus'] = workers
            try:
                ray.init(**options)
            except Exception as error:
                raise CliError(f'cannot start or reach Ray ({address or "local"}): '
                               f'{error}') from error
        self.task = ray.remote(run_job)
        self.pending = []

    def run(self, jobs):
        """Start one task per job; yield (job, records) as they finish."""
        ray = self.ray
        refs = {self.task.remote(job): job for job in jobs}
        self.pending = list(refs)
        while self.pending:
            done, self.pending = ray.wait(self.pending, num_returns=1)
            job = refs.pop(done[0])
            try:
                records = ray.get(done[0])
            except Exception as error:  # the task or its worker failed
                records = job_failure(job, f'ray task failed: {type(error).__name__}: '
                                           f'{" ".join(str(error).split())[:500]}')
            yield job, records

    def close(self, now=False):
        """Cancel the pending tasks and stop the Ray this backend started."""
        for ref in self.pending:
            self.ray.cancel(ref, force=True)
        if self.owned:
            self.ray.shutdown()
