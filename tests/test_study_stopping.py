"""A study driver's stop (`uav_marl.study.stopping.GracefulStop`) without Ray: a trial "training"
is a run directory whose lock this test holds, as a trial's Trainer would."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from uav_marl.study import stopping
from uav_marl.study.spec import load_spec
from uav_marl.study.stopping import GracefulStop, StudyInterrupted
from uav_marl.study.studydir import StudyDir


def trials():
    return load_spec({"name": "tiny", "train_preset": "smoke", "seeds": [0, 1],
                      "arms": {"ppo": {"run": {"algo": "ppo"}}}, "compare": []}).trials()


def held(run, release: threading.Event, taken: threading.Event) -> threading.Thread:
    """Hold `run`'s lock in a thread until `release` is set (a trial training until it stops)."""

    def hold():
        with run.lock("the test"):
            taken.set()
            release.wait(30)

    thread = threading.Thread(target=hold)
    thread.start()
    assert taken.wait(10)
    return thread


def fit_until_interrupted(seconds: float = 30) -> None:
    """What Tune's loop is to GracefulStop: busy until a KeyboardInterrupt ends it."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(0.05)
    raise AssertionError("no KeyboardInterrupt came")


def test_the_driver_waits_for_the_trial_training_then_stops(tmp_path):
    study, (training, waiting) = StudyDir(tmp_path), trials()
    release, taken = threading.Event(), threading.Event()
    holder = held(study.run(training), release, taken)
    with GracefulStop(study, [training, waiting], timeout=30) as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.3)
        assert stop.requested and study.run(training).stop_requested() and study.run(waiting).stop_requested()
        threading.Timer(1.0, release.set).start()  # the trial checkpoints and lets its lock go
        started = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            fit_until_interrupted()
        assert time.monotonic() - started < 10  # as soon as no trial trains, not at the timeout
    holder.join()
    assert stop.settled
    error = stop.interrupted(aborted=True)
    assert isinstance(error, StudyInterrupted) and "may not have saved" not in str(error)
    assert f"uav-marl study resume {study}" in str(error)


def test_a_trial_still_training_at_the_timeout_is_named(tmp_path):
    study, (training, _) = StudyDir(tmp_path), trials()
    release, taken = threading.Event(), threading.Event()
    holder = held(study.run(training), release, taken)
    try:
        with GracefulStop(study, [training], timeout=1.0) as stop:
            os.kill(os.getpid(), signal.SIGINT)
            with pytest.raises(KeyboardInterrupt):
                fit_until_interrupted()
            error = stop.interrupted(aborted=True)
    finally:
        release.set()
        holder.join()
    assert not stop.settled and f"{training.key} may not have saved a checkpoint" in str(error)


def test_a_second_signal_stops_at_once_and_signals_while_ray_shuts_down_are_ignored(tmp_path):
    study, (training, _) = StudyDir(tmp_path), trials()
    release, taken = threading.Event(), threading.Event()
    holder = held(study.run(training), release, taken)
    before = signal.getsignal(signal.SIGTERM)
    try:
        with GracefulStop(study, [training], timeout=30) as stop:
            os.kill(os.getpid(), signal.SIGTERM)
            with pytest.raises(KeyboardInterrupt):
                os.kill(os.getpid(), signal.SIGINT)
                fit_until_interrupted()
            stop.closing()
            os.kill(os.getpid(), signal.SIGTERM)  # ignored: Ray would be shutting down here
            time.sleep(0.2)
    finally:
        release.set()
        holder.join()
    assert signal.getsignal(signal.SIGTERM) == before  # put back


def test_a_finished_trial_gets_no_request(tmp_path, monkeypatch):
    study, (finished, other) = StudyDir(tmp_path), trials()
    monkeypatch.setattr(stopping, "trial_done", lambda run: run.path == study.run(finished).path)
    with GracefulStop(study, [finished, other], timeout=30) as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        with pytest.raises(KeyboardInterrupt):  # no trial trains: at once
            fit_until_interrupted()
    assert stop.settled and study.run(other).stop_requested() and not study.run(finished).stop_requested()


def test_a_signal_ignored_from_the_start_stays_ignored(tmp_path):
    """A driver a script starts with ``&`` ignores SIGINT: a Ctrl-C meant for the shell stops nothing."""
    study, (trial, _) = StudyDir(tmp_path), trials()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with GracefulStop(study, [trial], timeout=30) as stop:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
    assert not stop.requested and not study.run(trial).stop_requested()
