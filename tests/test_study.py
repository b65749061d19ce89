"""The study engine: specs, the CLI end to end on Ray Tune, kill-and-resume, a separate Ray
head with --address, and the statistics against hand computations."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import pickle
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from uav_marl.config import ConfigError
from uav_marl.evaluation_targets import first_reaching
from uav_marl.study import stats
from uav_marl.study.collect import code_note, code_summary
from uav_marl.study.spec import STUDY_PRESETS, load_spec, spec_from_dict
from uav_marl.study.studydir import StudyDir
from uav_marl.train.config import train_config_to_dict
from uav_marl.train.rundir import RunDir
from uav_marl.train.runner import Trainer

CLI = [sys.executable, "-m", "uav_marl.cli"]
REPORT_PNGS = ("final_scores", "sample_efficiency", "per_seed_curves", "wind_resilience", "performance_profile",
               "time_to_target")


def tiny_spec(**changes) -> dict:
    """Two arms x two seeds on the smoke preset."""
    spec = {"name": "tiny", "train_preset": "smoke", "seeds": [0, 1],
            "arms": {"td3": {"run": {"algo": "td3"}}, "ppo": {"run": {"algo": "ppo"}}}, "compare": [["td3", "ppo"]]}
    spec.update(changes)
    return spec


def write_spec(path: Path, spec: dict) -> Path:
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def metrics_without_wall_clock(run: RunDir, kind: str) -> pd.DataFrame:
    return pd.read_csv(run.metrics_csv(kind)).drop(columns="wall_seconds")


# --- specs ---------------------------------------------------------------------------------------


def test_presets_resolve_to_the_grid_they_promise():
    comparison = load_spec("comparison")
    trials = comparison.trials()
    assert len(trials) == 4 * 5 and set(comparison.seeds) == {0, 1, 2, 3, 4}
    assert [t.arm for t in trials[:4]] == list(comparison.arms)  # seed by seed: a partial study has every arm
    by_arm = {t.arm: t.config for t in trials if t.seed == 0}
    central, shared = by_arm["td3_centralized"], by_arm["td3_shared"]
    # Equal gradient updates per episode: the shared arm's update ratio is divided by the UAV count.
    assert central.td3.update_to_data == pytest.approx(shared.td3.update_to_data * 3)
    assert by_arm["ppo_shared"].ppo.batch_size == 3 * by_arm["ppo_centralized"].ppo.batch_size
    assert {c.run.episodes for c in by_arm.values()} == {960}
    assert load_spec("paper").trials()[0].config.run.episodes == 46_000
    assert all(t.config.run.seed == t.seed and not t.config.run.progress for t in trials)


@pytest.mark.parametrize(("spec", "message"), [
    (tiny_spec(arms={}), "grid is empty"),
    (tiny_spec(seeds=[]), "grid is empty"),
    ({**tiny_spec(), "armz": {}}, "did you mean 'arms'"),
    (tiny_spec(arms={"a": {"td3": {"learnin_rate": 1e-3}}}, compare=[]), "did you mean 'learning_rate'"),
    (tiny_spec(arms={"a": {"run": {"episodes": 0}}}, compare=[]), "run.episodes"),
    (tiny_spec(arms={"a": {"rn": {"algo": "td3"}}}, compare=[]), "did you mean 'run'"),
    (tiny_spec(overrides={"td3": {"batch_sise": 3}}), "did you mean 'batch_size'"),
    (tiny_spec(compare=[["td3", "sac"]]), "unknown arm 'sac'"),
    (tiny_spec(compare=[["td3", "td3"]]), "with itself"),
    (tiny_spec(seeds=[0, 0]), "twice"),
    (tiny_spec(seeds=[-1]), "seeds"),
    (tiny_spec(name="a b"), "name"),
    (tiny_spec(train_preset="nope"), "preset"),
])
def test_bad_specs_are_clear_errors(spec, message):
    with pytest.raises(ConfigError, match=message):
        spec_from_dict(spec)


def test_a_duplicate_arm_in_a_spec_file_is_an_error(tmp_path):
    text = yaml.safe_dump(tiny_spec(), sort_keys=False)
    path = tmp_path / "dup.yaml"
    path.write_text(text + "\n".join(["arms:", "  td3: {}"]) + "\n")
    with pytest.raises(ConfigError, match="given twice"):
        load_spec(path)
    (tmp_path / "dup.json").write_text('{"arms": {"a": {}, "a": {}}}')
    with pytest.raises(ConfigError, match="given twice"):
        load_spec(tmp_path / "dup.json")
    (tmp_path / "empty.yaml").write_text("")
    with pytest.raises(ConfigError, match="empty"):
        load_spec(tmp_path / "empty.yaml")
    with pytest.raises(ConfigError, match="neither a preset"):
        load_spec("no-such-study")


def test_study_without_ray_says_how_to_install():
    code = ("import sys; sys.modules['ray'] = None\n"
            "import uav_marl; env = uav_marl.parallel_env(); env.reset(seed=0)\n"
            "from uav_marl.cli import main; raise SystemExit(main(['study', 'run', 'smoke']))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "pip install 'uav-marl[study]'" in result.stderr


# --- statistics ----------------------------------------------------------------------------------


def hand_iqm(values: np.ndarray) -> float:
    """Mean of the middle half of the sorted values (here 8 of 16: a multiple of 4)."""
    ordered = np.sort(values.ravel())
    quarter = len(ordered) // 4
    return float(ordered[quarter:len(ordered) - quarter].mean())


def hand_probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """Per task: (pairs with x > y + half the ties) / all pairs; then the mean over tasks."""
    per_task = []
    for task in range(x.shape[1]):
        wins = sum((a > b) + 0.5 * (a == b) for a in x[:, task] for b in y[:, task])
        per_task.append(wins / (len(x) * len(y)))
    return float(np.mean(per_task))


def test_rliable_aggregates_match_hand_computations():
    rng = np.random.default_rng(3)
    x, y = rng.normal(20, 2, (8, 2)), rng.normal(19, 2, (6, 2))
    y[0, 0] = x[0, 0]  # a tie, counted as half
    estimates = stats.aggregate_intervals({"x": x, "y": y})
    assert estimates["x"]["iqm"] == pytest.approx(hand_iqm(x))
    assert estimates["x"]["mean"] == pytest.approx(x.mean())
    for arm in ("x", "y"):
        for name in ("iqm", "mean"):
            assert estimates[arm][f"{name}_low"] < estimates[arm][name] < estimates[arm][f"{name}_high"]
    p, low, high = stats.probability_of_improvement(x, y)
    assert p == pytest.approx(hand_probability_of_improvement(x, y))
    assert 0.0 <= low <= p <= high <= 1.0
    assert stats.probability_of_improvement(x + 100, y)[0] == 1.0
    # A fixed random state per arm: an arm's interval is the same whatever other arms are beside it.
    assert stats.aggregate_intervals({"x": x})["x"] == estimates["x"]
    assert stats.aggregate_intervals({"y": y})["y"] == estimates["y"]
    assert stats.aggregate_intervals({"y": y, "x": x[:5]})["y"] == estimates["y"]
    ratio, low, high = stats.std_ratio(x, y)
    assert ratio == pytest.approx(np.std(x.mean(1), ddof=1) / np.std(y.mean(1), ddof=1))
    assert stats.verdict(0.6, 0.9, 0.5) == "holds" and stats.verdict(0.1, 0.4, 0.5) == "does not hold"
    assert stats.verdict(0.4, 0.6, 0.5).startswith("inconclusive")
    assert stats.verdict(0.2, 0.8, 1.0, higher_holds=False) == "holds"
    curves = stats.iqm_curves({"x": np.stack([x, x + 1], axis=-1)})["x"]
    assert curves.shape == (3, 2) and curves[0] == pytest.approx([hand_iqm(x), hand_iqm(x) + 1])


def test_the_report_names_the_code_each_trial_ran():
    assert code_summary({}) == "not recorded"
    assert code_summary({"code_revision": "abc", "resumed_with_revisions": ["def+dirty"]}) == "abc then def+dirty"
    assert code_summary({"code_revision": None}) == "unidentified"
    assert code_note({"a/seed_0": "abc", "a/seed_1": "abc"}).startswith("Code: every trial ran abc ")
    mixed = code_note({"a/seed_0": "abc", "a/seed_1": "abc", "b/seed_0": "not recorded"})
    assert "2 different code revisions" in mixed and "abc: a/seed_0, a/seed_1" in mixed


def test_time_to_target_is_the_first_point_where_every_scenario_reaches_it():
    points = np.array([10.0, 20.0, 30.0, 40.0])
    values = np.array([[1.0, 5.0], [9.0, 5.0], [9.0, 9.0], [1.0, 1.0]])
    assert first_reaching(points, values, np.array([8.0, 8.0])) == 30.0
    assert first_reaching(points, values, np.array([10.0, 1.0])) == float("inf")


# --- the engine end to end -----------------------------------------------------------------------


def run_cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    result = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


@pytest.mark.slow
def test_smoke_study_through_the_cli_matches_plain_training_and_reports(tmp_path):
    spec_file = write_spec(tmp_path / "tiny.yaml", tiny_spec())
    study = tmp_path / "study"
    run_cli("study", "run", str(spec_file), "--out", str(study), "--max-concurrent", "2")
    spec = load_spec(spec_file)
    for trial in spec.trials():
        run = RunDir(StudyDir(study).trial_dir(trial))
        assert run.path == study / "trials" / trial.arm / f"seed_{trial.seed}"
        manifest = run.manifest()
        assert manifest["finished"] and manifest["created"]
        assert run.config().run.seed == trial.seed
        assert run.config() == trial.config
    # A trial equals `uav-marl train` with the same resolved settings, bit for bit (bar wall-clock).
    trial = spec.trials()[0]
    plain = RunDir(Trainer(trial.config, tmp_path / "plain").train())
    for kind in ("train", "eval"):
        pd.testing.assert_frame_equal(metrics_without_wall_clock(RunDir(StudyDir(study).trial_dir(trial)), kind),
                                      metrics_without_wall_clock(plain, kind))
    run_cli("study", "report", str(study), "--episodes", "2")
    report = study / "report"
    scores = pd.read_csv(report / "scores.csv")
    assert {"arm", "seed", "scenario", "r_fair", "reward"} <= set(scores.columns)
    assert len(scores) == 4 * 2 and set(scores["scenario"]) == {"eval-a", "eval-b"}
    curves = pd.read_csv(report / "curves.csv")
    assert set(curves.groupby(["arm", "seed"]).size().index) == {(a, s) for a in ("td3", "ppo") for s in (0, 1)}
    for name in REPORT_PNGS:
        assert (report / f"{name}.png").stat().st_size > 1000
    text = (report / "report.md").read_text()
    assert "probability of improvement" in text.lower() and "paper's claims" in text
    assert "Code: every trial ran " in text
    # The study's concurrency and machine come from engine.json, which each driver extends.
    drivers = json.loads((study / "engine.json").read_text())["drivers"]
    assert [d["max_concurrent"] for d in drivers.values()] == [2] and "2 trials at a time" in text
    assert f"Trials ran on {next(iter(drivers.values()))['machine']}" in text
    assert {"r_fair_on_station", "on_station_episodes"} <= set(scores.columns) and "IQM on station" in text
    # The cached final evaluation is reused for the same K.
    info = json.loads((RunDir(StudyDir(study).trial_dir(trial)).final_eval_dir / "info.json").read_text())
    assert info["episodes"] == 2
    # A second study reuses the first one's trials with the same config and trains only the new arm.
    grown = write_spec(tmp_path / "grown.yaml", tiny_spec(
        name="grown", arms={"td3": {"run": {"algo": "td3"}}, "td3_bf16": {"td3": {"precision": "bf16"}}},
        compare=[["td3_bf16", "td3"]]))
    second = tmp_path / "second"
    run_cli("study", "run", str(grown), "--out", str(second), "--max-concurrent", "2", "--reuse", str(study))
    engine = json.loads((second / "engine.json").read_text())
    assert set(engine["trial_configs"]) == {f"{arm}/seed_{k}" for arm in ("td3", "td3_bf16") for k in (0, 1)}
    reused = engine["reused"]
    assert reused == {f"td3/seed_{k}": str((study / "trials" / "td3" / f"seed_{k}").resolve()) for k in (0, 1)}
    for k in (0, 1):
        copy, origin = RunDir(second / "trials" / "td3" / f"seed_{k}"), RunDir(study / "trials" / "td3" / f"seed_{k}")
        assert copy.manifest() == origin.manifest() and copy.train_csv.read_bytes() == origin.train_csv.read_bytes()
        # Checkpoints and the final model are hard links (never written again); the rest is copied.
        checkpoint = next(copy.checkpoints_dir.glob("*/*"))
        assert checkpoint.samefile(origin.path / checkpoint.relative_to(copy.path))
        assert copy.final_model.samefile(origin.final_model) and not copy.train_csv.samefile(origin.train_csv)
        assert RunDir(second / "trials" / "td3_bf16" / f"seed_{k}").finished()
    run_cli("study", "report", str(second), "--episodes", "2")
    text = (second / "report" / "report.md").read_text()
    assert "td3_bf16" in text and "Copied from another study with `--reuse`" in text
    # Its wall-clock covers the trials it trained; the copies were timed where they trained.
    assert re.search(r"study wall-clock \d+ min \(the 2 trials trained here; the 2 copied in with --reuse", text)
    # Several sources: every trial is found, the first source given wins a config both hold.
    third = tmp_path / "third"
    run_cli("study", "run", str(grown), "--out", str(third), "--reuse", str(study), str(second))
    reused = json.loads((third / "engine.json").read_text())["reused"]
    assert reused == {f"{arm}/seed_{k}": str((origin / "trials" / arm / f"seed_{k}").resolve())
                      for arm, origin in (("td3", study), ("td3_bf16", second)) for k in (0, 1)}


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _kill_tree(pid: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pid, signal.SIGKILL)


class Payload:
    """Pickled, it touches a marker file when loaded: what a hostile tuner.pkl would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def files_state(folder: Path) -> dict[str, tuple[int, int]]:
    """{relative path: (size, mtime)} of every file under `folder` (but its lock file)."""
    return {str(f.relative_to(folder)): (f.stat().st_size, f.stat().st_mtime_ns)
            for f in folder.rglob("*") if f.is_file() and f.name != "study.lock"}


def ray_processes(study: Path) -> list[int]:
    """Processes of the private Ray that a driver of `study` started (by its temporary folder)."""
    import psutil

    from uav_marl.study.engine import ray_temp_dir

    marker = str(ray_temp_dir(study.resolve()))
    found = []
    for process in psutil.process_iter(["cmdline"]):
        with contextlib.suppress(psutil.Error):
            if marker in " ".join(process.info["cmdline"] or []):
                found.append(process.pid)
    return found


def plant_payloads(study: Path, storage: Path, marker: Path) -> None:
    """A tuner.pkl payload in every place Tune's restore would read one: the study's own tune/
    folder (as an older study kept it) and each experiment the study names."""
    engine = json.loads((study / "engine.json").read_text())
    for folder in [study / "tune", *(storage / name for name in engine["experiments"])]:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "tuner.pkl").write_bytes(pickle.dumps(Payload(marker)))


@pytest.mark.slow
def test_killed_study_resumes_from_its_run_directories_alone(tmp_path):
    """A killed study on a storage it shares with another study, copied and resumed, then resumed
    itself: each touches only itself, no tuner.pkl is ever loaded, a deleted finished trial is
    trained again and named, and the interrupted trial resumes exactly."""
    spec = tiny_spec(seeds=[0, 1], overrides={"run": {"episodes": 24, "eval_every_episodes": 4,
                                                      "checkpoint_every_episodes": 4}})
    spec_file = write_spec(tmp_path / "kill.yaml", spec)
    study, storage, marker = tmp_path / "study", tmp_path / "storage", tmp_path / "payload-ran"
    driver = subprocess.Popen([*CLI, "study", "run", str(spec_file), "--out", str(study), "--max-concurrent", "1",
                               "--storage", str(storage)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    trials = load_spec(spec_file).trials()
    runs = [RunDir(StudyDir(study).trial_dir(t)) for t in trials]
    try:
        deadline = time.monotonic() + 400
        # Kill once one trial has finished and the next has written a checkpoint of its own.
        while not (any((r.final_eval_dir / "info.json").exists() for r in runs)
                   and any(r.is_run() and not r.finished() and r.manifest()["checkpoints"] for r in runs)):
            assert driver.poll() is None and time.monotonic() < deadline, "the study ended before it could be killed"
            time.sleep(0.2)
    finally:
        _kill_tree(driver.pid)
        driver.wait()
    done = [r for r in runs if (r.final_eval_dir / "info.json").exists()]
    before = {r.path: (r.manifest()["final_model"]["sha256"], r.train_csv.stat().st_mtime_ns) for r in done}
    # Another study on the same storage runs to its end meanwhile, in an experiment of its own.
    other = tmp_path / "other"
    run_cli("study", "run", str(write_spec(tmp_path / "other.yaml", tiny_spec(name="other", seeds=[0]))),
            "--out", str(other), "--storage", str(storage))
    other_files = files_state(other)
    # A copy of the killed study, with a finished trial's folder removed, resumes at a higher concurrency.
    copy = tmp_path / "copy"
    shutil.copytree(study, copy)
    removed = next(t for t, r in zip(trials, runs, strict=True) if r in done)
    shutil.rmtree(StudyDir(copy).trial_dir(removed))
    plant_payloads(copy, storage, marker)
    plant_payloads(study, storage, marker)
    original = files_state(study)
    resumed_copy = run_cli("study", "resume", str(copy), "--max-concurrent", "2")
    assert f"{removed.key}: no run directory" in resumed_copy.stderr
    assert files_state(study) == original and files_state(other) == other_files  # the copy touched only itself
    assert all(RunDir(StudyDir(copy).trial_dir(t)).finished() for t in trials)
    run_cli("study", "resume", str(study))
    assert not marker.exists(), "a planted tuner.pkl was loaded"
    # Whatever the killed driver's private Ray left running, the next driver stopped it.
    assert not ray_processes(study) and not ray_processes(copy)
    assert files_state(other) == other_files
    # Four drivers, four experiments of their own (the copy's engine.json also lists the original's first).
    names = {name for d in (study, other, copy) for name in json.loads((d / "engine.json").read_text())["experiments"]}
    assert len(names) == 4 and all((storage / name).is_dir() for name in names)
    for run in done:  # finished trials are kept as they were
        assert (run.manifest()["final_model"]["sha256"], run.train_csv.stat().st_mtime_ns) == before[run.path]
    for run in runs:
        assert run.finished()
        train = pd.read_csv(run.train_csv)
        assert train["episode"].is_unique and len(train) == 24
        assert not pd.read_csv(run.eval_csv).duplicated(["episode", "scenario", "eval_episode"]).any()
    # The interrupted trial resumed exactly: equal to an uninterrupted run, in the study and its copy.
    interrupted = next(r for t, r in zip(trials, runs, strict=True) if r.path not in before)
    trial = trials[runs.index(interrupted)]
    plain = RunDir(Trainer(trial.config, tmp_path / "plain").train())
    for kind in ("train", "eval"):
        for run in (interrupted, RunDir(StudyDir(copy).trial_dir(trial))):
            pd.testing.assert_frame_equal(metrics_without_wall_clock(run, kind),
                                          metrics_without_wall_clock(plain, kind))


@pytest.mark.slow
def test_sigterm_stops_a_study_driver_as_ctrl_c_does(tmp_path):
    """`kill DRIVER` (SIGTERM) takes Ctrl-C's way out without losing the trial's work: the trial
    training checkpoints after its current episodes (no periodic checkpoint comes before the end
    here), the one not started returns at once, the driver shuts its Ray down, says how to resume
    and exits 130; `study resume` then finishes both, from that checkpoint and from the start."""
    spec = tiny_spec(seeds=[0, 1], arms={"ppo": {"run": {"algo": "ppo"}}}, compare=[],
                     overrides={"run": {"episodes": 24, "checkpoint_every_episodes": 24}})
    spec_file = write_spec(tmp_path / "term.yaml", spec)
    study = tmp_path / "study"
    driver = subprocess.Popen([*CLI, "study", "run", str(spec_file), "--out", str(study), "--max-concurrent", "1"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    runs = [RunDir(StudyDir(study).trial_dir(t)) for t in load_spec(spec_file).trials()]
    try:
        deadline = time.monotonic() + 300
        while not any(r.metrics_rows("train") for r in runs):  # one trial training, its first chunk done
            assert driver.poll() is None and time.monotonic() < deadline, "the study ended before it could be stopped"
            time.sleep(0.2)
        driver.terminate()
        _, stderr = driver.communicate(timeout=120)
    finally:
        _kill_tree(driver.pid)
    assert driver.returncode == 130, stderr[-3000:]
    assert f"uav-marl study resume {study}" in stderr and "save a checkpoint after their current episodes" in stderr
    assert "had not saved a checkpoint" not in stderr  # every trial stopped in time
    trained, waiting = sorted(runs, key=lambda r: -r.metrics_rows("train"))
    assert not trained.finished() and 0 < trained.checkpoint_episodes() < 24 and not trained.stop_requested()
    assert not waiting.is_run()  # returned before it began; its request waits for the next driver to drop it
    assert not ray_processes(study), "the stopped driver left its Ray running"
    run_cli("study", "resume", str(study))
    for run in runs:
        assert run.finished() and len(pd.read_csv(run.train_csv)) == 24 and not run.stop_requested()


@pytest.mark.slow
def test_study_joins_a_separate_ray_head_with_address(tmp_path):
    port = _free_port()
    temp_dir = Path(f"/tmp/ray-{uuid.uuid4().hex[:8]}")  # short: Ray's socket paths must fit 107 bytes
    ray_bin = Path(sys.executable).with_name("ray")
    start = subprocess.run([str(ray_bin), "start", "--head", f"--port={port}", "--num-cpus=2",
                            "--include-dashboard=false", f"--temp-dir={temp_dir}", "--disable-usage-stats"],
                           capture_output=True, text=True, timeout=180)
    assert start.returncode == 0, start.stderr[-2000:]
    try:
        spec_file = write_spec(tmp_path / "cluster.yaml", tiny_spec(seeds=[0]))
        storage = tmp_path / "storage"
        missing_storage = subprocess.run([*CLI, "study", "run", str(spec_file), "--out", str(tmp_path / "x"),
                                          "--address", f"127.0.0.1:{port}"], capture_output=True, text=True,
                                         timeout=60)
        assert missing_storage.returncode == 2 and "--storage" in missing_storage.stderr
        clustered = tmp_path / "clustered"
        run_cli("study", "run", str(spec_file), "--out", str(clustered), "--address", f"127.0.0.1:{port}",
                "--storage", str(storage))
        assert all(RunDir(StudyDir(clustered).trial_dir(t)).finished() for t in load_spec(spec_file).trials())
        engine = json.loads((clustered / "engine.json").read_text())
        assert engine["address"] == f"127.0.0.1:{port}" and engine["storage"] == str(storage)
        assert (storage / engine["experiments"][0]).is_dir()  # Tune's experiment went to the given storage
    finally:
        _stop_ray_head(temp_dir, port)


def _stop_ray_head(temp_dir: Path, port: int) -> None:
    """Kill only the processes of the head started with `temp_dir` on `port`, children included
    (`ray stop` would also stop every other Ray on this machine)."""
    import psutil

    def belongs(process: psutil.Process) -> bool:
        cmdline = " ".join(process.info["cmdline"] or [])
        return str(temp_dir) in cmdline or f":{port}" in cmdline

    doomed = set()
    for process in psutil.process_iter(["cmdline"]):
        with contextlib.suppress(psutil.Error):
            if belongs(process):
                doomed |= {process, *process.children(recursive=True)}
    for process in doomed:
        with contextlib.suppress(psutil.Error):
            process.kill()
    psutil.wait_procs(list(doomed), timeout=10)
    shutil.rmtree(temp_dir, ignore_errors=True)


def test_train_config_round_trip_of_every_comparison_arm():
    for trial in load_spec("comparison").trials()[:4]:
        assert spec_from_dict({"arms": {"a": train_config_to_dict(trial.config)}}).trials()[0].config == trial.config
    assert set(STUDY_PRESETS) == {"comparison", "paper", "td3_update", "long", "long_centralized", "marl", "smoke"}
    # td3_update's fp32 arm is comparison's td3_centralized, so `--reuse` finds its trials.
    precision = {t.arm: t.config for t in load_spec("td3_update").trials() if t.seed == 0}
    comparison = {t.arm: t.config for t in load_spec("comparison").trials() if t.seed == 0}
    assert precision["td3_centralized"] == comparison["td3_centralized"]
    assert precision["td3_centralized_bf16"].td3.precision == "bf16"
    # The candidate studies' baseline is the quick preset as it was (uniform warm-up), so they stay
    # reproducible; the second one's aoa_follow arm is today's quick preset, comparison's arm.
    uniform = dataclasses.replace(comparison["td3_centralized"], td3=dataclasses.replace(
        comparison["td3_centralized"].td3, warmup_policy="uniform"))
    candidates = {}
    for spec in ("td3_quick_candidates.yaml", "td3_quick_candidates_2.yaml"):
        candidates = {t.arm: t.config for t in load_spec(Path(__file__).parents[1] / "examples" / "study_specs" /
                                                         spec).trials() if t.seed == 0}
        assert candidates["td3_centralized"] == uniform
    assert candidates["td3_aoa_warmup"] == comparison["td3_centralized"]
    # The long-budget study is comparison's centralized TD3 with the fast update, for 2400 episodes.
    long_budget = load_spec(Path(__file__).parents[1] / "examples" / "study_specs" / "td3_long_budget.yaml")
    fast = comparison["td3_centralized"]
    fast = dataclasses.replace(fast, run=dataclasses.replace(fast.run, episodes=2400), td3=dataclasses.replace(
        fast.td3, precision="bf16", fused_optimizer=True, flush_denormal=True))
    assert [t.config for t in long_budget.trials() if t.seed == 0] == [fast]


def test_the_long_study_is_comparison_at_ten_thousand_episodes_and_reuses_its_centralized_half():
    from uav_marl.train.config import training_digest

    comparison = {t.key: t.config for t in load_spec("comparison").trials()}
    long, centralized = load_spec("long"), load_spec("long_centralized")
    assert [t.arm for t in long.trials()][:4] == ["td3_centralized", "ppo_centralized", "td3_shared", "ppo_shared"]
    for trial in long.trials():
        quick, config = comparison[trial.key], trial.config
        assert (config.run.episodes, config.run.eval_every_episodes) == (10_000, 250)
        assert config.td3.warmup_policy == "uniform" and quick.td3.warmup_policy == "aoa_follow"
        exact = (config.td3.precision, config.td3.flat_update, config.td3.fused_optimizer, config.td3.flush_denormal)
        assert exact == ("fp32", True, False, True)  # bit for bit SB3's update, on any CPU
        assert config.ppo == quick.ppo and config.env == quick.env and config.run.mode == quick.run.mode
    # Its centralized pair is the study run first, so `--reuse` of it leaves only the shared pair to train.
    digests = {training_digest(t.config) for t in long.trials()}
    assert {training_digest(t.config) for t in centralized.trials()} < digests
    assert centralized.compare == (("td3_centralized", "ppo_centralized"),)


@pytest.mark.parametrize(("example", "preset"), [("long_ppo_centralized", "long"), ("marl_on_policy", "marl"),
                                                    ("marl_masac_seed_2", "marl")])
def test_the_example_studies_of_part_of_a_preset_train_as_its_trials_do(example, preset):
    """Their trials are the preset's, so `--reuse` of them (or of their archives) copies them."""
    from uav_marl.train.config import training_digest

    part = load_spec(Path(__file__).parents[1] / "examples" / "study_specs" / f"{example}.yaml")
    whole = {t.key: training_digest(t.config) for t in load_spec(preset).trials()}
    assert {t.key: training_digest(t.config) for t in part.trials()}.items() < whole.items()
    assert set(part.compare) < set(load_spec(preset).compare) or not part.compare


@pytest.mark.parametrize(("args", "message"), [
    (["study", "run", "no-such-study"], "neither a preset"),
    (["study", "resume", "."], "not a study directory"),
    (["study", "report", "."], "not a study directory"),
    (["study", "frobnicate"], None),
])
def test_study_cli_mistakes_are_one_line_errors(args, message, capsys):
    from uav_marl.cli import main

    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    if message is not None:
        assert message in err and len(err.splitlines()) == 1


def test_reuse_mistakes_are_one_line_errors(tmp_path, capsys):
    from uav_marl.cli import main

    spec_file = write_spec(tmp_path / "tiny.yaml", tiny_spec())
    started = tmp_path / "started"
    started.mkdir()
    write_spec(started / "study.yaml", load_spec(spec_file).to_dict())
    (started / "engine.json").write_text(json.dumps({"storage": str(started), "experiment": "tune", "address": None}))
    never = tmp_path / "never"
    never.mkdir()
    write_spec(never / "study.yaml", load_spec(spec_file).to_dict())
    cases = [([str(spec_file), "--out", str(tmp_path / "a"), "--reuse", str(tmp_path)], "not a study directory"),
             ([str(spec_file), "--out", str(started), "--reuse", str(started)], "applies when a study starts"),
             ([str(spec_file), "--out", str(tmp_path / "b"), "--reuse", str(tmp_path / "b")], "not a study directory"),
             ([str(spec_file), "--out", str(never), "--reuse", str(never)], "another study's directory"),
             ([str(spec_file), "--out", str(tmp_path / "c"), "--reuse", str(never), str(tmp_path)],
              f"--reuse {tmp_path}: not a study directory")]
    for args, message in cases:
        assert main(["study", "run", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err


def test_training_digest_ignores_only_the_sections_the_algorithm_never_reads():
    from uav_marl.train.config import make_train_config, training_digest

    ppo = make_train_config("smoke", run__algo="ppo")
    td3 = make_train_config("smoke", run__algo="td3")
    assert training_digest(make_train_config("smoke", run__algo="ppo", td3__warmup_policy="aoa_follow")) == \
        training_digest(ppo)
    assert training_digest(make_train_config("smoke", run__algo="td3", ppo__n_epochs=7)) == training_digest(td3)
    assert training_digest(make_train_config("smoke", run__algo="td3", td3__warmup_policy="aoa_follow")) != \
        training_digest(td3)
    assert training_digest(make_train_config("smoke", run__algo="ppo", env__reward__slope=0.1)) != \
        training_digest(ppo)
    assert training_digest(ppo) != training_digest(td3)


def test_a_bad_spec_file_fails_before_anything_starts(tmp_path, capsys):
    from uav_marl.cli import main

    spec_file = write_spec(tmp_path / "bad.yaml", tiny_spec(arms={"a": {"td3": {"tua": 0.1}}}, compare=[]))
    assert main(["study", "run", str(spec_file), "--out", str(tmp_path / "out")]) == 2
    assert "did you mean 'tau'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_engine_overhead_benchmark_measures_both_paths(tmp_path):
    from uav_marl.bench.study_overhead import engine_overhead, run_study_overhead

    row = engine_overhead(episodes=4, eval_every=2, seeds=1, preset="smoke")
    assert row["train s (sum)"] > 0 and row["study s"] > row["final evaluations s"] > 0
    assert row["reports per trial"] == 2 and np.isfinite(row["overhead % of a quick trial"])
    out = tmp_path / "BENCHMARKS.md"
    body = run_study_overhead(out, episodes=4, eval_every=2, seeds=1, preset="smoke")
    assert "overhead s per trial" in body and "bench:study-overhead:start" in out.read_text()


def test_a_second_driver_of_one_study_is_refused(tmp_path, capsys):
    from filelock import FileLock

    from uav_marl.cli import main

    study = tmp_path / "study"
    study.mkdir()
    write_spec(study / "study.yaml", tiny_spec())
    (study / "engine.json").write_text(json.dumps({"storage": str(study), "experiment": "tune", "address": None}))
    with FileLock(study / "study.lock"):
        assert main(["study", "resume", str(study)]) == 2
    err = capsys.readouterr().err.strip()
    assert "in use by another `uav-marl study` driver" in err and len(err.splitlines()) == 1
