"""Stopping a study driver so that its trials keep what they trained since their last checkpoint.

A trial trains in a thread of a Ray worker, where no signal reaches it. So a driver's first Ctrl-C
or SIGTERM (``kill``, a scheduler, a session's end) does not end the driver: it writes a stop
request into the run directory of every trial it has not finished (`RunDir.request_stop`) and lets
Tune go on. A trial training now finishes its chunk of episodes, checkpoints and returns; one not
started yet returns at once; Tune's loop then ends by itself, having read every report (a trial's
report to Tune waits for the driver to read it, so leaving Tune's loop at the signal would leave a
trial waiting for good). The driver then says how to resume and exits with code 130.

A second Ctrl-C or SIGTERM, or `STOP_WAIT_SECONDS` without every trial done, ends the driver at
once: its Ray is stopped, and a trial that had not checkpointed resumes from its last periodic
checkpoint (named in the message). The next driver clears what requests are left
(`clear_stop_requests`) before it starts any trial. A signal the driver was started ignoring
(SIGINT in a job a script started with ``&``) stays ignored.
"""

from __future__ import annotations

import _thread
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

from uav_marl.study.spec import Trial
from uav_marl.study.studydir import StudyDir

STOP_WAIT_SECONDS = 120.0
"""How long a stopped driver waits for its trials: a chunk of episodes, an evaluation and a
checkpoint take seconds in every preset."""

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StudyInterrupted(KeyboardInterrupt):
    """A study driver was stopped (Ctrl-C or SIGTERM); its trials resume with `uav-marl study resume`."""


def clear_stop_requests(study: StudyDir, trials: Sequence[Trial]) -> None:
    """Drop the stop requests an earlier driver left (it was killed while its trials stopped)."""
    for trial in trials:
        study.run(trial).clear_stop_request()


def still_training(study: StudyDir, trials: Sequence[Trial]) -> list[str]:
    """The keys of `trials` whose run directory's lock holder lives (or runs on another host)."""
    return [t.key for t in trials if study.run(t).holder_alive() is not False]


class GracefulStop:
    """The driver's signal handling while Tune runs `trials` (see the module); a context manager
    for the main thread (elsewhere no signal can be handled, and it does nothing)."""

    def __init__(self, study: StudyDir, trials: Sequence[Trial], timeout: float = STOP_WAIT_SECONDS) -> None:
        self.study, self.trials, self.timeout = study, list(trials), timeout
        self.requested = False
        self._previous: dict[int, Any] = {}
        self._timer: threading.Timer | None = None

    def __enter__(self) -> GracefulStop:
        if threading.current_thread() is threading.main_thread():
            self._previous = {signum: signal.signal(signum, self._on_signal) for signum in SIGNALS
                              if signal.getsignal(signum) is not signal.SIG_IGN}
        return self

    def __exit__(self, *exc: object) -> None:
        if self._timer is not None:
            self._timer.cancel()
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _on_signal(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt  # the second signal, or the wait's end
        self.requested = True
        for trial in self.trials:
            run = self.study.run(trial)
            run.path.mkdir(parents=True, exist_ok=True)
            run.request_stop(f"its study driver got {signal.Signals(signum).name}")
        print(f"\nuav-marl: {signal.Signals(signum).name}: the trials training now save a checkpoint after their "
              f"current episodes, then the driver stops (up to {self.timeout:.0f} s; Ctrl-C or SIGTERM again to stop "
              "at once)", file=sys.stderr, flush=True)
        self._timer = threading.Timer(self.timeout, _thread.interrupt_main, args=(signal.SIGTERM,))
        self._timer.daemon = True
        self._timer.start()

    def interrupted(self, aborted: bool) -> StudyInterrupted:
        """The error the driver ends with; `aborted`: it left Tune's loop before every trial was done."""
        late = still_training(self.study, self.trials) if aborted else []
        note = (f"; {', '.join(late)} had not saved a checkpoint and resume from their last periodic one"
                if late else "")
        return StudyInterrupted(f"study stopped{note}; continue it with: uav-marl study resume {self.study}")
