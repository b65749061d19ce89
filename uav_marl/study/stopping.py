"""Stopping a study driver so that its trials keep what they trained since their last checkpoint.

A trial trains in a thread of a Ray worker, where no signal reaches it. So a driver's first Ctrl-C
or SIGTERM (``kill``, a scheduler, a session's end) does not end the driver: it writes a stop
request into the run directory of every trial it has not finished (`RunDir.request_stop`) and lets
Tune go on reading the trials' reports. A trial training now finishes its chunk of episodes,
checkpoints and returns; one not started yet, or done training but not evaluated, returns at once.
As soon as no trial trains any more (or Tune's loop has ended), the driver stops its Ray, says how
to resume and exits with code 130.

A second Ctrl-C or SIGTERM, or `STOP_WAIT_SECONDS` with trials still training, ends the driver at
once: a trial that had not checkpointed resumes from its last periodic checkpoint (named in the
message). Signals that come while Ray shuts down are ignored. The next driver drops the requests
left (`clear_stop_requests`) before it starts any trial. A signal the driver was started ignoring
(SIGINT in a job a script started with ``&``) stays ignored.
"""

from __future__ import annotations

import _thread
import logging
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from uav_marl.study.spec import Trial
from uav_marl.study.studydir import StudyDir, trial_done
from uav_marl.train.runner import STOP_SIGNALS

logger = logging.getLogger(__name__)

STOP_WAIT_SECONDS = 120.0
"""How long a stopped driver waits for its trials: a chunk of episodes, an evaluation and a
checkpoint take seconds in the presets measured (BenchMARL's chunks are one collection and its
updates)."""

POLL_SECONDS = 0.5


class StudyInterrupted(KeyboardInterrupt):
    """A study driver was stopped (Ctrl-C or SIGTERM); its trials resume with `uav-marl study resume`."""


def clear_stop_requests(study: StudyDir, trials: Sequence[Trial]) -> None:
    """Drop the stop requests an earlier driver left (the trials it did not start, or one it killed)."""
    for trial in trials:
        study.run(trial).clear_stop_request()


def still_training(study: StudyDir, trials: Sequence[Trial]) -> list[str]:
    """The keys of `trials` whose run directory's lock holder lives (or runs on another host,
    where this cannot tell)."""
    return [t.key for t in trials if study.run(t).holder_alive() is not False]


class GracefulStop:
    """The driver's signal handling from Tune's start to its Ray's end (see the module); a context
    manager for the main thread (elsewhere no signal can be handled, and it does nothing)."""

    def __init__(self, study: StudyDir, trials: Sequence[Trial], timeout: float = STOP_WAIT_SECONDS) -> None:
        self.study, self.trials, self.timeout = study, list(trials), timeout
        self.requested = False
        self.settled = False
        """No trial was training any more when the wait ended: nothing was lost."""
        self._closing = False
        self._lock = threading.Lock()
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> GracefulStop:
        if threading.current_thread() is threading.main_thread():
            self._previous = {signum: signal.signal(signum, self._on_signal) for signum in STOP_SIGNALS
                              if signal.getsignal(signum) is not signal.SIG_IGN}
        return self

    def __exit__(self, *exc: object) -> None:
        self.closing()
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def closing(self) -> None:
        """From here on (Ray shutting down) signals are ignored and the wait interrupts nothing."""
        with self._lock:
            self._closing = True

    def _on_signal(self, signum: int, frame: Any) -> None:
        if self._closing:
            return
        if self.requested:
            raise KeyboardInterrupt  # the second signal, or the end of the wait
        self.requested = True
        for trial in self.trials:
            run = self.study.run(trial)
            try:
                if not trial_done(run):
                    run.path.mkdir(parents=True, exist_ok=True)
                    run.request_stop(f"its study driver got {signal.Signals(signum).name}")
            except OSError as err:  # the trial's folder being replaced: it resumes from its last checkpoint
                logger.warning(f"{run.path}: could not ask it to stop ({err})")
        print(f"\nuav-marl: {signal.Signals(signum).name}: the trials training now save a checkpoint after their "
              f"current episodes, then the driver stops (up to {self.timeout:.0f} s; Ctrl-C or SIGTERM again to stop "
              "at once)", file=sys.stderr, flush=True)
        threading.Thread(target=self._wait, args=(signum,), daemon=True).start()

    def _wait(self, signum: int) -> None:
        """Until no trial trains (or the timeout), then end Tune's loop: the trials not started
        would only be started by Tune to return at once."""
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            time.sleep(POLL_SECONDS)
            if not still_training(self.study, self.trials):
                self.settled = True
                break
        with self._lock:
            if not self._closing:
                _thread.interrupt_main(signum)  # the handler this class installed for the signal received

    def interrupted(self, aborted: bool, failed: Sequence[str] = ()) -> StudyInterrupted:
        """The error the driver ends with; `aborted`: it left Tune's loop while trials may have been
        training; `failed`: errors of trials that ended in the meantime."""
        late = still_training(self.study, self.trials) if aborted and not self.settled else []
        notes = [f"{', '.join(late)} may not have saved a checkpoint (they resume from their last periodic one)"
                 if late else "", f"{len(failed)} trials failed, first: {failed[0]}" if failed else ""]
        note = "".join(f"; {n}" for n in notes if n)
        return StudyInterrupted(f"study stopped{note}; continue it with: uav-marl study resume {self.study}")
