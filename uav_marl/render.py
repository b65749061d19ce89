"""Top-down rendering of one world: area, hotspot tracks, UEs, UAVs and footprints, wind.

Matplotlib draws into an off-screen Agg canvas (no global pyplot state), so `rgb_array`
works on headless machines; 'human' mode shows the same frame in a pyplot window when an
interactive backend is available.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from uav_marl.config import EnvConfig
from uav_marl.core import WorldStep

COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
           "tab:gray", "tab:olive", "tab:cyan")


def colour(index: int) -> str:
    """The colour used for UAV / hotspot `index` across renders and plots."""
    return COLOURS[index % len(COLOURS)]


class Renderer:
    """Draws `WorldStep`s of one configuration; artists are built once and updated per frame."""

    def __init__(self, config: EnvConfig, tracks: np.ndarray, agents: list[str], human: bool = False,
                 fps: int = 8, dpi: int = 100) -> None:
        world = config.world
        self.config = config
        self.agents = agents
        self.human = human
        self.fps = fps
        width, height = world.x_max - world.x_min, world.y_max - world.y_min
        scale = 6.0 / max(width, height)
        self.figure = Figure(figsize=(max(width * scale, 3.0), max(height * scale, 3.0)), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.figure)
        ax = self.figure.add_axes((0.1, 0.05, 0.86, 0.84))
        self.ax = ax
        ax.set_xlim(world.x_min - 20, world.x_max + 20)
        ax.set_ylim(world.y_min - 20, world.y_max + 20)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
        ax.add_patch(Rectangle((world.x_min, world.y_min), width, height, fill=False, lw=1.0, color="black"))
        radius = config.hotspots.radius
        self.ue_dots, self.uav_marks, self.footprints, self.hotspot_discs, self.labels = [], [], [], [], []
        for d in range(config.n_uavs):
            c = colour(d)
            ax.plot(tracks[:, d, 0], tracks[:, d, 1], color=c, lw=0.6, ls=":", alpha=0.7)
            self.hotspot_discs.append(ax.add_patch(Circle((0, 0), radius, fill=False, color=c, lw=0.6, alpha=0.6)))
            self.ue_dots.append(ax.plot([], [], ".", color=c, ms=2.5)[0])
            self.footprints.append(ax.add_patch(Circle((0, 0), radius, color=c, alpha=0.15)))
            self.uav_marks.append(ax.plot([], [], marker="^", color=c, ms=7, mec="black", mew=0.5)[0])
            self.labels.append(ax.text(0, 0, "", fontsize=6, color=c))
        # Wind: an arrow in a compass inset above the map, 1 m/s per unit of the inset.
        self.compass = self.figure.add_axes((0.02, 0.9, 0.09, 0.09))
        self.compass.set_xlim(-12, 12)
        self.compass.set_ylim(-12, 12)
        self.compass.set_xticks([])
        self.compass.set_yticks([])
        self.compass.set_aspect("equal")
        self.wind_arrow = None
        self.wind_text = self.figure.text(0.12, 0.935, "", fontsize=6)
        self.title = self.figure.text(0.12, 0.965, "", fontsize=7)
        self.window = None

    def draw(self, step: WorldStep, index: int = 0) -> np.ndarray:
        """Render world `index` of `step`; returns an (H, W, 3) uint8 image."""
        uav, ues = step.uav_position[index], step.ue_position[index]
        centres, sinr = step.hotspot_centre[index], step.ue_sinr_db[index].mean(axis=-1)
        for d, agent in enumerate(self.agents):
            self.ue_dots[d].set_data(ues[d, :, 0], ues[d, :, 1])
            self.uav_marks[d].set_data([uav[d, 0]], [uav[d, 1]])
            self.footprints[d].center = tuple(uav[d])
            self.hotspot_discs[d].center = tuple(centres[d])
            self.labels[d].set_position((uav[d, 0] + 25, uav[d, 1] + 15))
            self.labels[d].set_text(f"{agent}\n{sinr[d]:.1f} dB")
        wind = step.wind[index]
        speed = float(np.hypot(*wind))
        if self.wind_arrow is not None:
            self.wind_arrow.remove()
        self.wind_arrow = self.compass.arrow(0.0, 0.0, *np.clip(wind, -12, 12), width=0.8, color="black",
                                             length_includes_head=True) if speed > 0 else None
        self.wind_text.set_text(f"wind {speed:.1f} m/s")
        self.title.set_text(f"t = {step.t}   R_fair = {float(step.r_fair[index]):.1f}   "
                            f"sum rate = {float(step.sum_throughput_mbps[index]):.0f} Mbps")
        self.canvas.draw()
        frame = np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            self._show(frame)
        return frame

    def _show(self, frame: np.ndarray) -> None:
        import matplotlib
        import matplotlib.pyplot as plt

        if matplotlib.get_backend().lower() == "agg":
            return  # no display: drawing off-screen is all that 'human' can do here
        if self.window is None:
            plt.ion()
            fig = plt.figure("uav-marl")
            self.window = fig.add_axes((0, 0, 1, 1)).imshow(frame)
            fig.axes[0].set_axis_off()
        else:
            self.window.set_data(frame)
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        if self.window is not None:
            import matplotlib.pyplot as plt

            plt.close(self.window.figure)
            self.window = None
