"""Per-episode channel state: LoS draws, correlated shadowing and fast fading (SPEC section 4).

Links are indexed (world b, hotspot h, UE n, UAV d): the UE (h, n) is served by UAV h and
hears the other UAVs as interference on every resource block (full reuse).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uav_marl.config import EnvConfig, Registry
from uav_marl.core.pathloss import PathLossModel
from uav_marl.core.streams import RandomSource, as_stream

_DB = math.log(10.0) / 10.0


def db_to_linear(db: np.ndarray | float) -> np.ndarray | float:
    """10^(x/10), computed as exp(x ln(10) / 10), which numpy vectorizes (~4x faster than **)."""
    return np.exp(db * _DB)


def fading_gain_pairs(shape: tuple[int, ...], k_db: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Unit-mean fast-fading power gains |h|^2 for both link states from one set of draws.

    h = a + b g with g ~ CN(0, 1): Rician with K = a^2 / b^2 (LoS), Rayleigh (a = 0, b = 1,
    NLoS). With |g|^2 = E ~ Exp(1) and phase phi ~ U(0, 2 pi), |h|^2 = a^2 + b^2 E +
    2 a b sqrt(E) cos(phi). Both come from one block of uniforms (E by inversion, E = -ln(1 - u)),
    the cheapest draw numpy offers.

    Returns:
        (rayleigh, rician - rayleigh), float32 arrays of `shape`: a link in LoS gets their sum,
        an NLoS link the first, so the state can be chosen after the draw by arithmetic.
    """
    k = 10.0 ** (k_db / 10.0)
    f32 = np.float32
    a2 = f32(k / (k + 1.0))
    # In place: at large batches fresh temporaries cost more (page faults) than the arithmetic.
    energy, excess = rng.random((2, *shape), dtype=f32)
    np.subtract(f32(1.0), energy, out=energy)
    np.log(energy, out=energy)
    np.negative(energy, out=energy)
    excess *= f32(2.0 * np.pi)
    np.cos(excess, out=excess)
    excess *= np.sqrt(energy)
    excess *= f32(2.0 * math.sqrt(k) / (k + 1.0))
    # Rician minus Rayleigh: a^2 + (b^2 - 1) E + 2 a b sqrt(E) cos(phi), with b^2 - 1 = -a^2.
    excess += a2
    excess -= a2 * energy
    return energy, excess


def rician_power_gains(los: np.ndarray, k_db: float, n_prb: int, rng: np.random.Generator) -> np.ndarray:
    """Fast-fading power gains per PRB, float32, shape los.shape + (n_prb,): Rician where `los`
    is True, Rayleigh elsewhere (see `fading_gain_pairs`)."""
    rayleigh, rician_excess = fading_gain_pairs((*los.shape, n_prb), k_db, rng)
    return rayleigh + los[..., None] * rician_excess


class FadingBlocks:
    """I.i.d. fading drawn for several steps at once.

    At one world a step's few thousand gains cost less in arithmetic than in numpy call
    overhead, so the draws and transforms of up to `max_steps` steps (and `max_gains` gains)
    are made in one go; each step then only selects the state of its links. The gains are
    independent over steps and links exactly as per-step draws would be. Blocks stop at the
    episode's end (reset plus `steps` steps), so no draw is wasted. Drawn per world (a per-world
    `Stream`), each world's blocks are those of a single world's sampler.
    """

    MAX_STEPS = 32
    """Steps per block at most (by default)."""
    MAX_GAINS = 2**20
    """Gains per block at most (by default), unless one step has more."""

    def __init__(self, link_shape: tuple[int, ...], steps: int, k_db: float, n_prb: int, max_steps: int = MAX_STEPS,
                 max_gains: int = MAX_GAINS) -> None:
        self.shape = (*link_shape, n_prb)
        self.calls_per_episode = steps + 1
        self.k_db = k_db
        self.block_steps = max(1, min(max_steps, max_gains // math.prod(self.shape)))
        """Steps per block when one generator draws for every world."""
        self.world_block_steps = max(1, min(max_steps, max_gains // math.prod(self.shape[1:])))
        """Steps per block when each world draws from its own generator (those of one world)."""
        self.reset()

    @staticmethod
    def memory_bytes(links: int, steps: int, n_prb: int) -> int:
        """About the memory the sampler holds: a few float32 arrays of a block's gains (at most
        `MAX_GAINS`, or `MAX_STEPS` steps of `links` links; beyond, the per-step arrays dominate)."""
        return 4 * 4 * min(FadingBlocks.MAX_GAINS, FadingBlocks.MAX_STEPS * links * n_prb)

    def reset(self) -> None:
        """Start the episode with an empty block."""
        self.rayleigh = self.rician_excess = np.empty((0, *self.shape), dtype=np.float32)
        self.next = 0
        self.drawn = 0

    def start_episode(self, rng: RandomSource) -> None:
        """The fading-sampler interface: an empty block (the draws happen step by step)."""
        self.reset()

    def step_gains(self, los: np.ndarray, t: int, rng: RandomSource) -> np.ndarray:
        """The fading-sampler interface: `gains` of the next step."""
        return self.gains(los, rng)

    def gains(self, los: np.ndarray, rng: RandomSource) -> np.ndarray:
        """Power gains (link_shape + (n_prb,)) of the next step for links in state `los`."""
        if self.next == len(self.rayleigh):
            stream = as_stream(rng)
            worlds = self.shape[0]
            block = self.block_steps if stream.worlds_per_draw(worlds) == worlds else self.world_block_steps
            size = min(block, max(1, self.calls_per_episode - self.drawn))
            self.rayleigh, self.rician_excess = stream.draw(lambda generator, part: fading_gain_pairs(
                (size, part.stop - part.start, *self.shape[1:]), self.k_db, generator), worlds, axis=1)
            self.next = 0
            self.drawn += size
        step = self.next
        self.next += 1
        gains = self.rician_excess[step]  # each step's slice is used once, so combine in place
        gains *= los[..., None]
        gains += self.rayleigh[step]
        return gains


class FadingTrace:
    """Pre-generated per-episode fading, walked by each link from a random offset.

    The trace holds `rows` PRB vectors for each state (Rayleigh, Rician). Link l at step t
    reads row (offset_l + t) mod rows, with distinct offsets, so at any step no two links
    share a row and, with rows >= episode length, no link repeats a row within an episode.
    This is the fading-trace technique of system-level simulators; it replaces ~2 draws per
    gain per step by one gather. Each state's rows are followed by a copy of its first
    steps + 1 rows, so that the lookup needs no modulo. Drawn per world (a per-world `Stream`),
    each world has the trace of a single world's sampler, and the tables are stacked.
    """

    def __init__(self, link_shape: tuple[int, ...], steps: int, k_db: float, n_prb: int,
                 rng: RandomSource | None = None) -> None:
        self.link_shape, self.steps, self.k_db, self.n_prb = link_shape, steps, k_db, n_prb
        self.rows, self.stride = self.layout(link_shape[0])
        self.table: np.ndarray | None = None
        self.offsets: np.ndarray | None = None
        if rng is not None:
            self.start_episode(rng)

    @staticmethod
    def memory_bytes(links: int, steps: int, n_prb: int) -> int:
        """Memory of the trace table (two states, rows plus the wrap-around copy, float32)."""
        return 2 * (max(links, steps + 1) + steps + 1) * n_prb * 4

    def layout(self, worlds: int) -> tuple[int, int]:
        """(rows, stride) of one trace for `worlds` worlds: rows per state, and rows plus the copy."""
        rows = max(worlds * math.prod(self.link_shape[1:]), self.steps + 1)
        return rows, rows + self.steps + 1

    def start_episode(self, rng: RandomSource) -> None:
        """Draw the episode's trace and each link's offset into it."""
        stream = as_stream(rng)
        self.rows, self.stride = self.layout(stream.worlds_per_draw(self.link_shape[0]))
        self.table, self.offsets = stream.draw(self._draw_trace, self.link_shape[0])

    def _draw_trace(self, rng: np.random.Generator, worlds: slice) -> tuple[np.ndarray, np.ndarray]:
        """The trace table (2 stride, n_prb) of `worlds` and their links' offsets, counted from the
        start of the stacked tables."""
        steps, n_worlds = self.steps, worlds.stop - worlds.start
        states = np.zeros((2, self.rows), dtype=bool)
        states[1] = True  # first Rayleigh (NLoS), then Rician (LoS): the LoS flag selects the half
        table = rician_power_gains(states, self.k_db, self.n_prb, rng)
        table = np.concatenate((table, table[:, :steps + 1]), axis=1).reshape(2 * self.stride, self.n_prb)
        shape = (n_worlds, *self.link_shape[1:])
        offsets = rng.permutation(self.rows)[:math.prod(shape)].reshape(shape)
        return table, offsets + worlds.start // n_worlds * 2 * self.stride

    def gains(self, los: np.ndarray, t: int) -> np.ndarray:
        """Power gains (link_shape + (n_prb,)) at step `t` (0 to steps) for links in state `los`."""
        return self.table[(self.offsets + t) + self.stride * los]

    def step_gains(self, los: np.ndarray, t: int, rng: RandomSource) -> np.ndarray:
        """The fading-sampler interface: `gains` at step `t` (the trace draws nothing per step)."""
        return self.gains(los, t)


FADING_SAMPLERS: Registry[type] = Registry("channel.fading_sampler")
"""Fast-fading samplers by the name of ``channel.fading_sampler``: classes built as
``(link_shape, steps, k_db, n_prb)`` with ``start_episode(rng)``, ``step_gains(los, t, rng)`` and a
static ``memory_bytes(links, steps, n_prb)``; `rng` is the fading `Stream` (`uav_marl.core.streams`),
whose worlds lie on the first axis of link_shape."""
FADING_SAMPLERS.register("iid", FadingBlocks)
FADING_SAMPLERS.register("trace", FadingTrace)


class LoSMode:
    """How the LoS state of the links is decided and how it enters the mean link power.

    A mode decides the state (`state`, from the 2-D distances) and may draw randomness per
    episode (`start_episode`); `link_power` then selects the LoS or NLoS path loss per link.
    A mode that mixes the states (such as 'expected') overrides `link_power`.
    """

    def start_episode(self, link_shape: tuple[int, ...], rng: RandomSource | None) -> None:
        """Draw the episode's LoS randomness (nothing by default) from the LoS `Stream` (the
        worlds on the first axis of `link_shape`)."""

    def state(self, channel: Channel, d2d: np.ndarray) -> np.ndarray:
        """The LoS state (bool, link shape) of links with 2-D distances `d2d`."""
        raise NotImplementedError

    def link_power(self, channel: Channel, d2d: np.ndarray, los_pl: np.ndarray,
                   nlos_pl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(LoS state, mean received power in mW) of every link."""
        los = self.state(channel, d2d)
        return los, channel.power_in_state(los, los_pl, nlos_pl)


LOS_MODES: Registry[type[LoSMode]] = Registry("channel.los", base=LoSMode)
"""LoS modes by the name of ``channel.los``."""


@LOS_MODES.register("consistent")
class ConsistentLoS(LoSMode):
    """Spatially consistent: one uniform u per link per episode; LoS while u < P_LoS(d_2D)."""

    def start_episode(self, link_shape: tuple[int, ...], rng: RandomSource | None) -> None:
        self.draw = rng.random(link_shape)

    def state(self, channel: Channel, d2d: np.ndarray) -> np.ndarray:
        return self.draw < channel.pathloss.los_probability(d2d)


@LOS_MODES.register("always")
class AlwaysLoS(LoSMode):
    """Every link in LoS."""

    def state(self, channel: Channel, d2d: np.ndarray) -> np.ndarray:
        return np.full(d2d.shape, True)


@LOS_MODES.register("never")
class NeverLoS(LoSMode):
    """Every link in NLoS."""

    def state(self, channel: Channel, d2d: np.ndarray) -> np.ndarray:
        return np.full(d2d.shape, False)


@LOS_MODES.register("expected")
class ExpectedLoS(LoSMode):
    """The path gain weighted by P_LoS; fading and the shadowing correlation follow the more
    likely state."""

    def link_power(self, channel: Channel, d2d: np.ndarray, los_pl: np.ndarray,
                   nlos_pl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p_los = channel.pathloss.los_probability(d2d)
        if channel.shadow is not None:
            los_pl = los_pl + channel.pathloss.shadowing_std_los_db * channel.shadow
            nlos_pl = nlos_pl + channel.pathloss.shadowing_std_nlos_db * channel.shadow
        power = p_los * db_to_linear(channel.tx_dbm - los_pl) + (1.0 - p_los) * db_to_linear(channel.tx_dbm - nlos_pl)
        return p_los >= 0.5, power


class Channel:
    """Large-scale link power and fast fading for B worlds over one episode."""

    def __init__(self, config: EnvConfig, batch: int) -> None:
        ch = config.channel
        self.config = ch
        self.pathloss = PathLossModel(config)
        self.los_mode = LOS_MODES[ch.los]()
        self.link_shape = (batch, config.n_uavs, config.hotspots.ues_per_hotspot, config.n_uavs)
        self.steps = config.episode.max_steps
        self.noise_mw = db_to_linear(ch.noise_dbm_per_mhz + 10.0 * math.log10(ch.bandwidth_mhz))
        # Gudmundson: correlation over the distance a UE moves in one step.
        step_m = config.hotspots.speed * config.world.dt
        self.rho = (math.exp(-step_m / ch.decorrelation_los_m), math.exp(-step_m / ch.decorrelation_nlos_m))
        self.innovation = tuple(math.sqrt(1.0 - r * r) for r in self.rho)
        self.tx_dbm = ch.tx_power_dbm + ch.antenna_gain_dbi
        self.shadow: np.ndarray | None = None
        self.sampler = (FADING_SAMPLERS[ch.fading_sampler](self.link_shape, self.steps, ch.rician_k_db, ch.n_prb)
                        if ch.fading else None)
        self.los: np.ndarray | None = None

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if "los_mode" not in state:  # pickled by a version before the registries (an older checkpoint)
            self.los_mode = LOS_MODES[self.config.los]()
            if state.get("los_draw") is not None:
                self.los_mode.draw = state["los_draw"]
            self.sampler = None
            if self.config.fading and state.get("trace") is not None:
                old = state["trace"]
                self.sampler = FadingTrace(self.link_shape, self.steps, self.config.rician_k_db, self.config.n_prb)
                self.sampler.table, self.sampler.offsets = old.table, old.offsets
            elif self.config.fading:
                self.sampler = state["blocks"]
            for name in ("los_draw", "trace", "blocks"):
                self.__dict__.pop(name, None)

    def reset(self, rng_los: RandomSource | None, rng_shadow: RandomSource | None,
              rng_fading: RandomSource | None) -> None:
        """Draw the episode's LoS randomness, initial shadowing and (if the sampler draws them) fading."""
        self.los_mode.start_episode(self.link_shape, rng_los)
        self.shadow = rng_shadow.standard_normal(self.link_shape) if self.config.shadowing else None
        if self.sampler is not None:
            self.sampler.start_episode(rng_fading)
        self.los = None

    def advance_shadowing(self, rng_shadow: RandomSource) -> None:
        """One step of the unit-variance AR(1) shadowing process along the UE's motion.

        The step's correlation is that of the link's current state (LoS or NLoS).
        """
        if self.shadow is None:
            return
        rho = self.rho[1] + self.los * (self.rho[0] - self.rho[1])
        innovation = self.innovation[1] + self.los * (self.innovation[0] - self.innovation[1])
        self.shadow = rho * self.shadow + innovation * rng_shadow.standard_normal(self.link_shape)

    def power_in_state(self, los: np.ndarray, los_pl: np.ndarray, nlos_pl: np.ndarray) -> np.ndarray:
        """Mean received power (mW) of links in state `los` (LoS path loss where True), shadowed."""
        # Select by arithmetic on the 0/1 mask: np.where is slow on random masks.
        pathloss = nlos_pl + los * (los_pl - nlos_pl)
        if self.shadow is not None:
            sigma_los, sigma_nlos = self.pathloss.shadowing_std_los_db, self.pathloss.shadowing_std_nlos_db
            pathloss = pathloss + (sigma_nlos + los * (sigma_los - sigma_nlos)) * self.shadow
        return db_to_linear(self.tx_dbm - pathloss)

    def link_power(self, d2d: np.ndarray, d3d: np.ndarray) -> np.ndarray:
        """Mean received power (mW) per link, before fast fading; also sets the LoS state."""
        los_pl, nlos_pl = self.pathloss.pathloss_db(d3d)
        self.los, power = self.los_mode.link_power(self, d2d, los_pl, nlos_pl)
        return power

    def fading(self, t: int, rng_fading: RandomSource) -> np.ndarray | None:
        """Fast-fading power gains (links + (n_prb,)) for the current LoS state, or None if off."""
        if self.sampler is None:
            return None
        return self.sampler.step_gains(self.los, t, rng_fading)
