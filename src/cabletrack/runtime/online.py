"""Online self-calibration in the live service: the identifier's fits in a child process beside the cycle.

The cycle offers each tracking cycle to a :class:`control.OnlineIdentifier` (the measured pose with
its covariance, the lengths the drums hold, the load cells: cheap, in the cycle). When a fit is due,
its inputs (a :class:`control.online_identification.FitJob`) go to a child process started with
the service: a fit takes a minute of CPU (150 samples, the cameras' errors with the robot's) and
would stall a control period of seconds if it ran in the cycle or in a thread under the same
interpreter lock. The cycle asks
:meth:`BackgroundIdentification.poll` once a period; when the child's outcome is there it is judged
(``OnlineIdentifier.finish_fit``) and the cycle swaps the model in between two periods
(``TrackingController.replace_model``: the drums do not jump). One fit runs at a time; a fit that
is due while one runs waits for it. :meth:`close` stops the child by its process handle (the
service's stop does not wait a minute for a model it will not use).
"""

from __future__ import annotations

import multiprocessing as mp
import queue

from cabletrack.control.online_identification import FitJob, FitOutcome, OnlineIdentifier, OnlineUpdate, run_fit

__all__ = ["BackgroundIdentification"]


def _worker(jobs, results) -> None:
    """The child: one fit per job until the None that ends it."""
    for job in iter(jobs.get, None):
        results.put(run_fit(job))


class BackgroundIdentification:
    """An OnlineIdentifier whose fits run in a child process (module docstring), started here, before
    the run (a fresh interpreter imports cabletrack in about a second: not in a cycle); jobs and
    outcomes go through queues, whose writes do not wait for the child. start_method: the
    multiprocessing start method ('spawn': nothing of the service's threads in the child)."""

    def __init__(self, identifier: OnlineIdentifier, *, start_method: str = "spawn"):
        self.identifier = identifier
        self._ctx = mp.get_context(start_method)
        self._job: FitJob | None = None
        self.fits_started = 0
        self._proc = None
        self._start_worker()

    def _start_worker(self) -> None:
        self._jobs, self._results = self._ctx.Queue(), self._ctx.Queue()
        self._proc = self._ctx.Process(target=_worker, args=(self._jobs, self._results), daemon=True,
                                       name="cabletrack-identify")
        self._proc.start()

    @property
    def running(self) -> bool:
        """A fit is under way."""
        return self._job is not None

    @property
    def pid(self) -> int | None:
        """The child's process id (None once closed)."""
        return None if self._proc is None else self._proc.pid

    def offer(self, t_s: float, dt_s: float, T_W_R, covariance, lengths_m, tensions_n, temperature_c) -> bool:
        """A tracking cycle's sample (as OnlineIdentifier.offer); starts a fit when one is due and none
        runs. Returns whether a fit was started."""
        self.identifier.offer(t_s, dt_s, T_W_R, covariance, lengths_m, tensions_n, temperature_c)
        if self.running or self._proc is None or not self.identifier.due():
            return False
        self._job = self.identifier.begin_fit()
        self._jobs.put(self._job)
        self.fits_started += 1
        return True

    def poll(self) -> OnlineUpdate | None:
        """The judged outcome of the running fit once it is there (None before, and when none runs); a
        child that died without one is a failed fit (and a new child is started)."""
        if self._job is None:
            return None
        try:
            outcome = self._results.get_nowait()
        except queue.Empty:
            if self._proc.is_alive():
                return None
            try:  # it may have put the outcome just before it ended
                outcome = self._results.get(timeout=0.5)
            except queue.Empty:
                outcome = FitOutcome(None, f"the fit's process ended with code {self._proc.exitcode} and no "
                                           "result", float("nan"), float("nan"))
                self._start_worker()
        job, self._job = self._job, None
        return self.identifier.finish_fit(job, outcome)

    def close(self) -> None:
        """Stop the child (a fit still running is of no use to a stopped service), by its handle."""
        if self._proc is not None:
            self._proc.terminate()
            self._proc.join(timeout=5)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout=5)
            for q in (self._jobs, self._results):
                q.close()
                q.cancel_join_thread()  # nothing left to deliver to a dead child
        self._proc, self._job = None, None
