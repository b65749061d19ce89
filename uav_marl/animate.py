"""Episode animation: the env's `rgb_array` frames of one evaluation episode as GIF or MP4."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from uav_marl.config import EnvConfig, atomic_path, scenario_config
from uav_marl.env import UAVParallelEnv
from uav_marl.evaluation import EVAL_SEED
from uav_marl.policy import Policy


def episode_frames(policy: Policy, config: EnvConfig, scenario: str = "eval-a", seed: int = EVAL_SEED,
                   steps: int | None = None) -> list[np.ndarray]:
    """Frames (H, W, 3) of one episode flown by `policy`, rendered by the ParallelEnv."""
    env = UAVParallelEnv(scenario_config(config, scenario), render_mode="rgb_array")
    env.reset(seed=seed)
    policy.reset(env.world)
    frames = [env.render()]
    limit = config.episode.max_steps if steps is None else min(steps, config.episode.max_steps)
    for _ in range(limit):
        actions = policy.act(env.last_step)[0]
        env.step({agent: actions[d] for d, agent in enumerate(env.possible_agents)})
        frames.append(env.render())
    env.close()
    return frames


def write_animation(frames: list[np.ndarray], out: str | os.PathLike, fps: int = 8) -> Path:
    """Write frames as .gif (Pillow) or .mp4 (needs ffmpeg on PATH), atomically."""
    out = Path(out)
    if out.suffix not in (".gif", ".mp4"):
        raise RuntimeError(f"{out}: unknown animation type '{out.suffix}'; allowed: .gif, .mp4")
    ffmpeg = shutil.which("ffmpeg") if out.suffix == ".mp4" else None
    if out.suffix == ".mp4" and ffmpeg is None:
        raise RuntimeError("writing .mp4 needs ffmpeg on PATH (not found); write a .gif instead")
    with atomic_path(out) as tmp:
        if out.suffix == ".gif":
            imageio.mimsave(tmp, frames, duration=1000.0 / fps, loop=0)
        else:
            height, width, _ = frames[0].shape
            command = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s",
                       f"{width}x{height}", "-r", str(fps), "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                       "-pix_fmt", "yuv420p", str(tmp)]
            subprocess.run(command, input=np.stack(frames).tobytes(), check=True)
    return out
