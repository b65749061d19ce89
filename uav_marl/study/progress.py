"""The study's progress bar, fed by polling its trials' run directories."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from tqdm import tqdm

from uav_marl.study.studydir import FinalEvalDir
from uav_marl.train.rundir import RunDir


class StudyProgress:
    """One progress bar for the whole study, fed by polling the trials' run directories (so it
    works the same for a fresh and a restored experiment): episodes over all trials, trials
    done and running. The rate and ETA count only the episodes trained since the bar started,
    so a resumed study's earlier trials do not inflate them."""

    def __init__(self, run_dirs: list[Path], episodes: list[int], interval: float = 2.0) -> None:
        self.runs, self.episodes, self.interval = [RunDir(p) for p in run_dirs], episodes, interval
        self.bar = tqdm(total=sum(episodes), initial=self._count(checkpointed=True)[2], unit="episode",
                        desc="study", dynamic_ncols=True)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def __enter__(self) -> StudyProgress:
        self.refresh()
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()
        self.refresh()
        self.bar.close()

    def _poll(self) -> None:
        while not self._stop.wait(self.interval):
            self.refresh()

    def _count(self, checkpointed: bool = False) -> tuple[int, int, int]:
        """(trials done, trials running, episodes trained over all trials); `checkpointed` counts
        an unfinished trial up to its last checkpoint only (where a resume rewinds it to)."""
        done = running = episodes = 0
        for run, total in zip(self.runs, self.episodes, strict=True):
            if FinalEvalDir.of(run).complete():
                done, episodes = done + 1, episodes + total
            elif run.exists():
                running += 1
                episodes += min(total, run.checkpoint_episodes() if checkpointed else run.train_rows())
        return done, running, episodes

    def refresh(self) -> None:
        done, running, episodes = self._count()
        self.bar.n = episodes
        self.bar.set_postfix_str(f"trials done {done}/{len(self.runs)}, running {running}", refresh=False)
        self.bar.refresh()
