"""Per-episode channel state: LoS draws, correlated shadowing and fast fading (SPEC section 4).

Links are indexed (world b, hotspot h, UE n, UAV d): the UE (h, n) is served by UAV h and
hears the other UAVs as interference on every resource block (full reuse).
"""

from __future__ import annotations

import math

import numpy as np

from uav_marl.config import EnvConfig
from uav_marl.core.pathloss import PathLossModel

_DB = math.log(10.0) / 10.0


def db_to_linear(db: np.ndarray | float) -> np.ndarray | float:
    """10^(x/10), computed as exp(x ln(10) / 10), which numpy vectorizes (~4x faster than **)."""
    return np.exp(db * _DB)


def rician_power_gains(los: np.ndarray, k_db: float, n_prb: int, rng: np.random.Generator) -> np.ndarray:
    """Unit-mean fast-fading power gains |h|^2 per PRB, float32, shape los.shape + (n_prb,).

    h = a + b g with g ~ CN(0, 1): Rician with K = a^2 / b^2 where `los` is True, Rayleigh
    (a = 0, b = 1) elsewhere. With |g|^2 = E ~ Exp(1) and phase phi ~ U(0, 2 pi),
    |h|^2 = a^2 + b^2 E + 2 a b sqrt(E) cos(phi). Both come from one block of uniforms
    (E by inversion, E = -ln(1 - u)), the cheapest draw numpy offers.
    """
    k = 10.0 ** (k_db / 10.0)
    los = los[..., None]
    f32 = np.float32
    # Per-state constants as arithmetic on the 0/1 mask (np.where is slow on random masks).
    a2 = los * f32(k / (k + 1.0))
    b2 = f32(1.0) - los * f32(k / (k + 1.0))
    two_ab = los * f32(2.0 * math.sqrt(k) / (k + 1.0))
    shape = (*los.shape[:-1], n_prb)
    uniforms = rng.random((2, *shape), dtype=f32)
    energy = -np.log1p(-uniforms[0])
    cos_phase = np.cos(f32(2.0 * np.pi) * uniforms[1])
    return a2 + b2 * energy + two_ab * np.sqrt(energy) * cos_phase


class FadingTrace:
    """Pre-generated per-episode fading, walked by each link from a random offset.

    The trace holds `rows` PRB vectors for each state (Rician, Rayleigh). Link l at step t
    reads row (offset_l + t) mod rows, with distinct offsets, so at any step no two links
    share a row and, with rows >= episode length, no link repeats a row within an episode.
    This is the fading-trace technique of system-level simulators; it replaces ~2 draws per
    gain per step by one gather.
    """

    def __init__(self, link_shape: tuple[int, ...], steps: int, k_db: float, n_prb: int,
                 rng: np.random.Generator) -> None:
        n_links = math.prod(link_shape)
        self.rows = max(n_links, steps + 1)
        states = np.zeros((2, self.rows), dtype=bool)
        states[0] = True  # first half Rician (LoS), second half Rayleigh (NLoS)
        self.table = rician_power_gains(states, k_db, n_prb, rng).reshape(2 * self.rows, n_prb)
        self.offsets = rng.permutation(self.rows)[:n_links].reshape(link_shape)

    def gains(self, los: np.ndarray, t: int) -> np.ndarray:
        """Power gains (link_shape + (n_prb,)) at step `t` for links in state `los`."""
        rows = (self.offsets + t) % self.rows
        return self.table[rows + self.rows * ~los]


class Channel:
    """Large-scale link power and fast fading for B worlds over one episode."""

    def __init__(self, config: EnvConfig, batch: int) -> None:
        ch = config.channel
        self.config = ch
        self.pathloss = PathLossModel(config)
        self.link_shape = (batch, config.n_uavs, config.hotspots.ues_per_hotspot, config.n_uavs)
        self.steps = config.episode.max_steps
        self.noise_mw = db_to_linear(ch.noise_dbm_per_mhz + 10.0 * math.log10(ch.bandwidth_mhz))
        # Gudmundson: correlation over the distance a UE moves in one step.
        step_m = config.hotspots.speed * config.world.dt
        self.rho = (math.exp(-step_m / ch.decorrelation_los_m), math.exp(-step_m / ch.decorrelation_nlos_m))
        self.innovation = tuple(math.sqrt(1.0 - r * r) for r in self.rho)
        self.tx_dbm = ch.tx_power_dbm + ch.antenna_gain_dbi
        self.los_draw: np.ndarray | None = None
        self.shadow: np.ndarray | None = None
        self.trace: FadingTrace | None = None
        self.los: np.ndarray | None = None

    def reset(self, rng_los: np.random.Generator, rng_shadow: np.random.Generator,
              rng_fading: np.random.Generator) -> None:
        """Draw the episode's LoS uniforms, initial shadowing and (if used) fading trace."""
        self.los_draw = rng_los.random(self.link_shape) if self.config.los == "consistent" else None
        self.shadow = rng_shadow.standard_normal(self.link_shape) if self.config.shadowing else None
        self.trace = (FadingTrace(self.link_shape, self.steps, self.config.rician_k_db, self.config.n_prb, rng_fading)
                      if self.config.fading and self.config.fading_sampler == "trace" else None)
        self.los = None

    def advance_shadowing(self, rng_shadow: np.random.Generator) -> None:
        """One step of the unit-variance AR(1) shadowing process along the UE's motion.

        The step's correlation is that of the link's current state (LoS or NLoS).
        """
        if self.shadow is None:
            return
        rho = self.rho[1] + self.los * (self.rho[0] - self.rho[1])
        innovation = self.innovation[1] + self.los * (self.innovation[0] - self.innovation[1])
        self.shadow = rho * self.shadow + innovation * rng_shadow.standard_normal(self.link_shape)

    def link_power(self, d2d: np.ndarray, d3d: np.ndarray) -> np.ndarray:
        """Mean received power (mW) per link, before fast fading; also sets the LoS state."""
        los_pl, nlos_pl = self.pathloss.pathloss_db(d3d)
        mode = self.config.los
        if mode == "expected":
            p_los = self.pathloss.los_probability(d2d)
            # Fading and the shadowing correlation follow the more likely state.
            self.los = p_los >= 0.5
            if self.shadow is not None:
                los_pl = los_pl + self.pathloss.shadowing_std_los_db * self.shadow
                nlos_pl = nlos_pl + self.pathloss.shadowing_std_nlos_db * self.shadow
            return p_los * db_to_linear(self.tx_dbm - los_pl) + (1.0 - p_los) * db_to_linear(self.tx_dbm - nlos_pl)
        if mode == "consistent":
            self.los = self.los_draw < self.pathloss.los_probability(d2d)
        else:
            self.los = np.full(self.link_shape, mode == "always")
        # Select by arithmetic on the 0/1 mask: np.where is slow on random masks.
        pathloss = nlos_pl + self.los * (los_pl - nlos_pl)
        if self.shadow is not None:
            sigma_los, sigma_nlos = self.pathloss.shadowing_std_los_db, self.pathloss.shadowing_std_nlos_db
            pathloss = pathloss + (sigma_nlos + self.los * (sigma_los - sigma_nlos)) * self.shadow
        return db_to_linear(self.tx_dbm - pathloss)

    def fading(self, t: int, rng_fading: np.random.Generator) -> np.ndarray | None:
        """Fast-fading power gains (links + (n_prb,)) for the current LoS state, or None if off."""
        if not self.config.fading:
            return None
        if self.trace is not None:
            return self.trace.gains(self.los, t)
        return rician_power_gains(self.los, self.config.rician_k_db, self.config.n_prb, rng_fading)
