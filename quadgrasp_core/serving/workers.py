"""A pool of daemon worker threads returning futures (they never delay the process's exit)."""

import concurrent.futures
import queue
import threading


class Workers:
    """
    A pool of daemon threads running submitted functions, returning futures.

    Daemon threads (unlike ``concurrent.futures.ThreadPoolExecutor``'s) do not delay the exit of
    the process after SIGINT while a long decomposition is still running.
    """

    def __init__(self, count, name):
        self._queue = queue.SimpleQueue()
        self._threads = [
            threading.Thread(target=self._run, name=f'{name}-{i}', daemon=True)
            for i in range(count)]
        for thread in self._threads:
            thread.start()

    def submit(self, function, *args):
        """Return a future of ``function(*args)`` run on a worker thread."""
        future = concurrent.futures.Future()
        self._queue.put((future, function, args))
        return future

    def shutdown(self):
        """Stop the threads after their current and queued jobs (daemon: exit does not wait)."""
        for _ in self._threads:
            self._queue.put(None)

    def _run(self):
        while True:
            job = self._queue.get()
            if job is None:
                return
            future, function, args = job
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(function(*args))
            except BaseException as exc:  # handed to the waiting caller
                future.set_exception(exc)
