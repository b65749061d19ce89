"""Horizontal wind as the superposition of switchable components (SPEC section 3).

A whole episode of wind is sampled at reset, because it does not depend on what the UAVs
do; the simulator then reads one row per step, and `wind_profile` draws the paper's Fig. 1
with exactly the code the simulator uses. The components (constant, shear, gust, turbulence)
live in `WIND_COMPONENTS`; a new one is one registration (see ARCHITECTURE.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from uav_marl.config import Registry, WindConfig
from uav_marl.config.fields import switches
from uav_marl.core.geometry import unit_vector
from uav_marl.core.streams import RandomSource, as_stream


@dataclass(frozen=True)
class WindComponent:
    """One additive part of the wind.

    `sample` returns the component over an episode, (steps, batch, 2) in m/s, given the wind
    config, the steps ``t`` (float, shape (steps, 1, 1)), the batch size, the episode's wind
    generator and the mean-direction unit vectors (1, batch, 2). `switch` names the `WindConfig`
    field, declared with `uav_marl.config.fields.switch`, that turns the component on: while it is
    off, `sample_wind` does not call `sample` (it draws nothing) and the component is zero. Wind
    presets name the switches they turn on; `wind_profile` turns every switch on to draw all
    components.

    Components sample in registration order, so one registered later leaves the draws of the
    built-in ones unchanged. With worlds seeded per world (`uav_marl.core.streams`), `sample` is
    called once per world, with that world's generator, a batch of 1 and its mean direction.
    """

    sample: Callable[[WindConfig, np.ndarray, int, np.random.Generator, np.ndarray], np.ndarray]
    switch: str

    def __post_init__(self) -> None:
        if self.switch not in switches(WindConfig):
            raise ValueError(f"WindComponent: switch {self.switch!r} is not a WindConfig switch; allowed: "
                             f"{', '.join(switches(WindConfig))} (add the field with switch(default) first)")


WIND_COMPONENTS: Registry[WindComponent] = Registry("wind components")
"""The wind's additive components, in the order they are drawn and summed."""


class WindProfile:
    """Wind velocity components over an episode, each of shape (steps, batch, 2) in m/s.

    Every component is an attribute by its name (``profile.gust``) and an entry of
    `components`, in the order of `WIND_COMPONENTS`.
    """

    def __init__(self, components: dict[str, np.ndarray], direction_rad: np.ndarray) -> None:
        self.components = components
        self.direction_rad = direction_rad
        """Mean direction per world (batch,), radians from east."""

    def __setstate__(self, state: dict[str, Any]) -> None:
        if "components" not in state:  # pickled by a version with four fixed fields (an older checkpoint)
            state = {"components": {name: state.pop(name) for name in ("constant", "shear", "gust", "turbulence")},
                     **state}
        self.__dict__.update(state)

    def __getattr__(self, name: str) -> np.ndarray:
        components = self.__dict__.get("components")
        if components is not None and name in components:
            return components[name]
        raise AttributeError(f"{type(self).__name__} has no attribute or wind component '{name}'")

    @property
    def total(self) -> np.ndarray:
        """The composite wind (steps, batch, 2) that moves the UAVs: the components summed in order."""
        parts = iter(self.components.values())
        total = next(parts)
        for part in parts:
            total = total + part
        return total


def constant_envelope(config: WindConfig, t: np.ndarray) -> np.ndarray:
    """Speed of the constant component at steps `t`: a linear ramp to |v0|, then flat."""
    if not config.constant:
        return np.zeros_like(t, dtype=np.float64)
    ramp = np.ones_like(t, dtype=np.float64) if config.ramp_steps == 0 else np.minimum(1.0, t / config.ramp_steps)
    return config.constant_speed * ramp


def shear_envelope(config: WindConfig, t: np.ndarray) -> np.ndarray:
    """Signed speed of the shear component: A sin(2 pi t / period)."""
    if not config.shear:
        return np.zeros_like(t, dtype=np.float64)
    return config.shear_amplitude * np.sin(2.0 * np.pi * t / config.shear_period)


def gust_envelope(config: WindConfig, t: np.ndarray) -> np.ndarray:
    """Speed of the discrete gust: V_g sin(pi (t - t0) / T_g) on [t0, t0 + T_g], else 0."""
    if not config.gust:
        return np.zeros_like(t, dtype=np.float64)
    phase = (t - config.gust_start) / config.gust_duration
    inside = (phase >= 0.0) & (phase <= 1.0)
    return np.where(inside, config.gust_peak * np.sin(np.pi * np.clip(phase, 0.0, 1.0)), 0.0)


def ar1_turbulence(config: WindConfig, steps: int, batch: int, rng: np.random.Generator) -> np.ndarray:
    """AR(1) turbulence per axis with stationary std ``turbulence_std``, started in stationarity.

    v(t+1) = alpha v(t) + w(t), w ~ N(0, std^2 (1 - alpha^2)), v(0) ~ N(0, std^2).
    """
    out = np.zeros((steps, batch, 2))
    if not config.turbulence or config.turbulence_std == 0.0:
        return out
    alpha, std = config.turbulence_alpha, config.turbulence_std
    noise = rng.standard_normal((steps, batch, 2))
    out[0] = std * noise[0]
    innovation = std * np.sqrt(1.0 - alpha * alpha)
    for t in range(1, steps):
        out[t] = alpha * out[t - 1] + innovation * noise[t]
    return out


def _constant(config: WindConfig, t: np.ndarray, batch: int, rng: np.random.Generator,
              mean_dir: np.ndarray) -> np.ndarray:
    return constant_envelope(config, t) * mean_dir


def _shear(config: WindConfig, t: np.ndarray, batch: int, rng: np.random.Generator,
           mean_dir: np.ndarray) -> np.ndarray:
    return shear_envelope(config, t) * mean_dir


def _gust(config: WindConfig, t: np.ndarray, batch: int, rng: np.random.Generator,
          mean_dir: np.ndarray) -> np.ndarray:
    return gust_envelope(config, t) * mean_dir


def _turbulence(config: WindConfig, t: np.ndarray, batch: int, rng: np.random.Generator,
                mean_dir: np.ndarray) -> np.ndarray:
    return ar1_turbulence(config, len(t), batch, rng)


WIND_COMPONENTS.register("constant", WindComponent(_constant, switch="constant"))
WIND_COMPONENTS.register("shear", WindComponent(_shear, switch="shear"))
WIND_COMPONENTS.register("gust", WindComponent(_gust, switch="gust"))
WIND_COMPONENTS.register("turbulence", WindComponent(_turbulence, switch="turbulence"))


def sample_wind(config: WindConfig, steps: int, batch: int, rng: RandomSource,
                direction_deg: float | None = None) -> WindProfile:
    """Sample an episode of wind for `batch` independent worlds.

    Args:
        config: wind settings.
        steps: number of steps (rows).
        batch: number of worlds.
        rng: generator or `Stream` for the direction (when not fixed) and the random components
            that are on.
        direction_deg: fixed mean direction; None uses ``config.direction_deg`` and, when that
            is None too, draws one uniformly per world.
    """
    fixed = config.direction_deg if direction_deg is None else direction_deg
    direction = (rng.uniform(0.0, 2.0 * np.pi, size=batch) if fixed is None
                 else np.full(batch, np.deg2rad(fixed)))
    t = np.arange(steps, dtype=np.float64)[:, None, None]
    mean_dir = unit_vector(direction)[None]  # (1, batch, 2)
    stream = as_stream(rng)

    def sampled(component: WindComponent) -> np.ndarray:
        return stream.draw(lambda generator, worlds: component.sample(
            config, t, worlds.stop - worlds.start, generator, mean_dir[:, worlds]), batch, axis=1)

    components = {name: sampled(component) if getattr(config, component.switch) else np.zeros((steps, batch, 2))
                  for name, component in WIND_COMPONENTS.items()}
    return WindProfile(components, direction)


def wind_profile(config: WindConfig | None = None, steps: int = 256, seed: int = 0,
                 direction_deg: float = 0.0) -> WindProfile:
    """One world's wind over `steps` steps, for plotting the paper's Fig. 1.

    Every registered component is returned whether or not `config` switches it on, so that each
    can be drawn; pass a config to change magnitudes.
    """
    config = config or WindConfig()
    everything_on = dataclasses.replace(config, **{c.switch: True for c in WIND_COMPONENTS.values()})
    return sample_wind(everything_on, steps, 1, np.random.default_rng(seed), direction_deg)
