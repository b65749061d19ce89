"""The environment configuration: one frozen dataclass per concern, paper values as defaults.

Every number of the model lives here (SPEC sections 1-6); code never repeats a literal.
Each field's docstring is its documentation (the CLI shows it as help text).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from uav_marl.config.fields import ConfigError, Section, bounded, switch

Point = tuple[float, float]


@dataclass(frozen=True)
class WorldConfig(Section):
    """The rectangular service area and the time step."""

    section = "world"
    x_min: float = bounded(-400.0, ge=-1e5, le=1e5)
    """West edge of the area (m)."""
    x_max: float = bounded(400.0, ge=-1e5, le=1e5)
    """East edge of the area (m)."""
    y_min: float = bounded(-600.0, ge=-1e5, le=1e5)
    """South edge of the area (m)."""
    y_max: float = bounded(600.0, ge=-1e5, le=1e5)
    """North edge of the area (m)."""
    dt: float = bounded(1.0, gt=0.0, le=60.0)
    """Seconds per environment step."""

    def _check(self) -> None:
        if self.x_max <= self.x_min:
            self.fail("x_max", f"got {self.x_max:g}; allowed: greater than world.x_min = {self.x_min:g}")
        if self.y_max <= self.y_min:
            self.fail("y_max", f"got {self.y_max:g}; allowed: greater than world.y_min = {self.y_min:g}")

    def contains(self, point: Point, margin: float = 0.0) -> bool:
        """Whether `point` lies inside the area shrunk by `margin` on every side."""
        x, y = point
        return (self.x_min + margin <= x <= self.x_max - margin
                and self.y_min + margin <= y <= self.y_max - margin)


@dataclass(frozen=True)
class HotspotConfig(Section):
    """Hotspots of first responders: rigid groups of UEs moving linearly, reflecting at the edges."""

    section = "hotspots"
    centres: tuple[tuple[float, float], ...] = ((-350.0, -550.0), (350.0, 0.0), (-350.0, 550.0))
    """Initial hotspot centres (m); hotspot d is served by UAV d, so this also sets the UAV count."""
    ues_per_hotspot: int = bounded(10, ge=1, le=1000)
    """UEs in each hotspot."""
    radius: float = bounded(50.0, gt=0.0, le=1e4)
    """UEs are uniform in a disc of this radius around the centre (m)."""
    ue_height: float = bounded(1.5, ge=1.5, le=22.5)
    """UE antenna height (m); TR 36.814 UMa covers 1.5-22.5 m."""
    speed: float = bounded(10.0, ge=0.0, le=100.0)
    """Hotspot speed (m/s)."""
    heading_deg: float = bounded(180.0, ge=-360.0, le=360.0)
    """Direction of motion at the start, degrees from east, counter-clockwise (180: right to left)."""
    ue_jitter_std: float = bounded(0.0, ge=0.0, le=100.0)
    """Std (m) of an i.i.d. per-step, per-UE displacement on top of the rigid group motion."""

    def _check(self) -> None:
        if not 1 <= len(self.centres) <= 16:
            self.fail("centres", f"got {len(self.centres)} hotspots; allowed: 1 to 16")


@dataclass(frozen=True)
class UAVConfig(Section):
    """UAV-mounted base stations (one per hotspot) and how wind moves them."""

    section = "uavs"
    height: float = bounded(100.0, ge=10.0, le=150.0)
    """Flight altitude (m); TR 36.814 UMa BS heights 10-150 m (UMa-AV: above 22.5 m, at most 100 m)."""
    r_max: float = bounded(20.0, gt=0.0, le=1000.0)
    """Largest commanded displacement per step (m)."""
    action_mapping: Literal["polar", "cartesian", "disc"] = "polar"
    """'polar' (the paper): a0 -> heading in [-180, 180) deg linearly, a1 -> distance in [0, r_max];
    'cartesian': a * r_max, shortened to r_max, which has no seam at +-180 deg for tanh policies;
    'disc': the square mapped onto the disc of radius r_max (elliptical grid mapping), so that full
    speed needs only one saturated component and every heading stays reachable (see README)."""
    wind_coupling: Literal["kinematic", "drag"] = "kinematic"
    """'kinematic': p += move + wind*dt (the paper); 'drag': velocity relaxes to command + wind."""
    mass: float = bounded(2.5, gt=0.0, le=1000.0)
    """UAV mass (kg), used by the drag coupling."""
    drag_coefficient: float = bounded(1.0, gt=0.0, le=1e4)
    """Linear drag coefficient (kg/s) of the drag coupling; time constant = mass / drag_coefficient."""
    initial_speed: float = bounded(10.0, ge=0.0, le=100.0)
    """Ground speed (m/s) at reset under the drag coupling, along a heading drawn per episode."""


@dataclass(frozen=True)
class WindConfig(Section):
    """Horizontal wind: superposition of constant, shear, gust and AR(1) turbulence (SPEC section 3)."""

    section = "wind"
    # Each wind component (core.wind.WIND_COMPONENTS) has a switch() field; a wind preset turns on
    # the components it names and every other switch off.
    constant: bool = switch(True)
    """Enable the constant (mean) component."""
    constant_speed: float = bounded(6.5, ge=0.0, le=50.0)
    """Mean wind speed |v0| reached after the ramp (m/s)."""
    ramp_steps: int = bounded(20, ge=0, le=100000)
    """Steps over which the constant component ramps linearly from 0 to |v0| (0: no ramp)."""
    direction_deg: float | None = bounded(None, ge=-360.0, le=360.0)
    """Direction the wind blows towards, degrees from east; None: drawn uniformly per episode."""
    shear: bool = switch(True)
    """Enable the slowly varying shear component (sinusoid along the mean direction)."""
    shear_amplitude: float = bounded(1.0, ge=0.0, le=50.0)
    """Shear amplitude (m/s)."""
    shear_period: float = bounded(180.0, gt=0.0, le=1e6)
    """Shear period (steps)."""
    gust: bool = switch(True)
    """Enable the discrete half-sine gust."""
    gust_peak: float = bounded(2.5, ge=0.0, le=50.0)
    """Gust peak V_g (m/s)."""
    gust_start: int = bounded(80, ge=0, le=100000)
    """Gust onset t0 (step)."""
    gust_duration: int = bounded(8, ge=1, le=100000)
    """Gust duration T_g (steps)."""
    turbulence: bool = switch(True)
    """Enable AR(1) turbulence on each axis."""
    turbulence_std: float = bounded(1.5, ge=0.0, le=50.0)
    """Stationary standard deviation of the turbulence per axis (m/s)."""
    turbulence_alpha: float = bounded(0.9, ge=0.0, lt=1.0)
    """AR(1) coefficient; the innovation std is turbulence_std * sqrt(1 - alpha^2)."""


@dataclass(frozen=True)
class ChannelConfig(Section):
    """Radio: 3GPP UMa path loss, LoS state, shadowing, fast fading, link budget (SPEC section 4)."""

    section = "channel"
    model: Literal["uma", "uma_av"] = "uma"
    """'uma': TR 36.814 UMa (UAV as BS); 'uma_av': TR 36.777 UMa-AV with the UAV as the aerial end."""
    carrier_ghz: float = bounded(2.0, ge=0.5, le=6.0)
    """Carrier frequency (GHz); TR 36.814 UMa is specified for 2-6 GHz."""
    bandwidth_mhz: float = bounded(5.0, gt=0.0, le=400.0)
    """System bandwidth B (MHz)."""
    n_prb: int = bounded(25, ge=1, le=275)
    """Physical resource blocks over which fast fading is drawn and SINR averaged."""
    tx_power_dbm: float = bounded(43.0, ge=-30.0, le=70.0)
    """Transmit power of each UAV-BS over the whole band (dBm)."""
    noise_dbm_per_mhz: float = bounded(-114.0, ge=-200.0, le=0.0)
    """Noise power spectral density (dBm/MHz)."""
    antenna_gain_dbi: float = bounded(0.0, ge=-30.0, le=30.0)
    """Antenna gain (dBi); omnidirectional by default."""
    los: Literal["consistent", "always", "never", "expected"] = "consistent"
    """LoS state: 'consistent' (one uniform per link per episode, LoS while u < P_LoS(d)),
    'always', 'never', or 'expected' (path gain weighted by P_LoS)."""
    street_width: float = bounded(20.0, gt=0.0, le=200.0)
    """Average street width W of the UMa NLoS formula (m)."""
    building_height: float = bounded(20.0, gt=0.0, le=200.0)
    """Average building height h of the UMa NLoS formula (m)."""
    environment_height: float = bounded(1.0, ge=0.0, le=1.4)
    """Effective environment height h_E of the UMa LoS breakpoint (m)."""
    shadowing: bool = True
    """Enable log-normal shadowing, correlated along the UE's motion (Gudmundson)."""
    shadowing_std_los_db: float | None = bounded(None, ge=0.0, le=30.0)
    """LoS shadowing std (dB); None: the model's value (UMa 4 dB, UMa-AV 4.64 exp(-0.0066 h))."""
    shadowing_std_nlos_db: float | None = bounded(None, ge=0.0, le=30.0)
    """NLoS shadowing std (dB); None: the model's value (6 dB)."""
    decorrelation_los_m: float = bounded(37.0, gt=0.0, le=1e5)
    """Shadowing decorrelation distance on LoS links (m)."""
    decorrelation_nlos_m: float = bounded(50.0, gt=0.0, le=1e5)
    """Shadowing decorrelation distance on NLoS links (m)."""
    fading: bool = True
    """Enable fast fading per PRB: Rician on LoS links, Rayleigh on NLoS links."""
    rician_k_db: float = bounded(9.0, ge=-30.0, le=40.0)
    """Rician K-factor of LoS links (dB)."""
    fading_sampler: Literal["iid", "trace"] = "iid"
    """'iid': fresh draws every step; 'trace': a per-episode pre-generated fading trace that each
    link walks through from a random offset (system-level-simulator style, several times faster)."""

    def _check(self) -> None:
        if self.model == "uma" and self.carrier_ghz < 2.0:
            self.fail("carrier_ghz", f"got {self.carrier_ghz:g}; allowed for model 'uma': 2 to 6 GHz")


@dataclass(frozen=True)
class ObservationConfig(Section):
    """Per-UAV observation: position history, mean SINR, AoA statistics (SPEC section 6)."""

    section = "observation"
    history: int = bounded(4, ge=1, le=64)
    """Number of past horizontal positions observed, current first."""
    position_source: Literal["gps", "dead_reckoning"] = "gps"
    """'gps': true position; 'dead_reckoning': start plus integrated commanded moves only."""
    aoa_noise_deg: float = bounded(0.0, ge=0.0, le=180.0)
    """Std of Gaussian noise on each UE's measured azimuth (degrees)."""
    sinr_center_db: float = bounded(10.0, ge=-100.0, le=100.0)
    """Mean SINR (dB) that maps to 0 in the observation."""
    sinr_halfrange_db: float = bounded(40.0, gt=0.0, le=200.0)
    """SINR (dB) distance from the centre that maps to +-1 (values beyond are clipped)."""
    agent_id: bool = False
    """Append a one-hot agent index (for parameter-shared policies)."""


@dataclass(frozen=True)
class RewardConfig(Section):
    """Reward: the paper's sigmoid of R_fair (eq. 13) or an alternative."""

    section = "reward"
    kind: Literal["sigmoid", "r_fair", "sum_rate", "local"] = "sigmoid"
    """'sigmoid': 1/(1+exp(-slope (R_fair - midpoint))) to every agent; 'r_fair': raw R_fair;
    'sum_rate': sum throughput (Mbps); 'local': per agent, the sigmoid of D times its own UEs'
    share of R_fair."""
    slope: float = bounded(0.25, gt=0.0, le=100.0)
    """Sigmoid slope c_s."""
    midpoint: float = bounded(20.0, ge=-1e4, le=1e4)
    """Sigmoid midpoint c_m."""


@dataclass(frozen=True)
class EpisodeConfig(Section):
    """Episode length and start positions (SPEC section 1)."""

    section = "episode"
    max_steps: int = bounded(256, ge=1, le=1_000_000)
    """Steps per episode; then truncation (never termination)."""
    start: Literal["random", "eval-a", "eval-b"] = "random"
    """UAV start: uniform in the area, or one of the paper's evaluation layouts."""
    eval_a_starts: tuple[tuple[float, float], ...] = ((0.0, 180.0), (0.0, 0.0), (0.0, -180.0))
    """UAV starts of evaluation scenario 'eval-a' (m)."""
    eval_b_starts: tuple[tuple[float, float], ...] = ((-180.0, 380.0), (180.0, 380.0), (-180.0, -380.0))
    """UAV starts of evaluation scenario 'eval-b' (m)."""
    eval_wind_direction_deg: float = bounded(0.0, ge=-360.0, le=360.0)
    """Fixed wind direction of the evaluation scenarios (degrees from east)."""


@dataclass(frozen=True)
class MetricsConfig(Section):
    """Thresholds of the reported metrics (SPEC section 5)."""

    section = "metrics"
    rate_threshold_mbps: float = bounded(0.1, ge=0.0, le=1e4)
    """A UE-step counts as served when its rate is at least this (Mbps) ..."""
    sinr_threshold_db: float = bounded(-5.0, ge=-100.0, le=100.0)
    """... and its effective SINR at least this (dB)."""
    rate_floor_mbps: float = bounded(1e-6, gt=0.0, le=1.0)
    """Rates are floored here before log10 in R_fair, so a UE in outage costs a finite penalty."""


SECTIONS = {
    "world": WorldConfig, "hotspots": HotspotConfig, "uavs": UAVConfig, "wind": WindConfig,
    "channel": ChannelConfig, "observation": ObservationConfig, "reward": RewardConfig,
    "episode": EpisodeConfig, "metrics": MetricsConfig,
}


@dataclass(frozen=True)
class EnvConfig(Section):
    """The whole simulator configuration; the defaults are the paper's setting."""

    world: WorldConfig = dataclasses.field(default_factory=WorldConfig)
    hotspots: HotspotConfig = dataclasses.field(default_factory=HotspotConfig)
    uavs: UAVConfig = dataclasses.field(default_factory=UAVConfig)
    wind: WindConfig = dataclasses.field(default_factory=WindConfig)
    channel: ChannelConfig = dataclasses.field(default_factory=ChannelConfig)
    observation: ObservationConfig = dataclasses.field(default_factory=ObservationConfig)
    reward: RewardConfig = dataclasses.field(default_factory=RewardConfig)
    episode: EpisodeConfig = dataclasses.field(default_factory=EpisodeConfig)
    metrics: MetricsConfig = dataclasses.field(default_factory=MetricsConfig)

    @property
    def n_uavs(self) -> int:
        """Number of UAV-BSs (= hotspots; UAV d serves hotspot d)."""
        return len(self.hotspots.centres)

    @property
    def n_ues(self) -> int:
        """Total number of UEs."""
        return self.n_uavs * self.hotspots.ues_per_hotspot

    def _check(self) -> None:
        world, hot = self.world, self.hotspots
        half_width = min(world.x_max - world.x_min, world.y_max - world.y_min) / 2
        if hot.radius >= half_width:
            raise ConfigError(f"hotspots.radius: got {hot.radius:g}; allowed: less than half the "
                              f"area's shorter side ({half_width:g} m)")
        for i, centre in enumerate(hot.centres):
            if not world.contains(centre, margin=hot.radius):
                raise ConfigError(f"hotspots.centres[{i}]: got {centre}; allowed: a point whose "
                                  f"{hot.radius:g} m disc lies inside the area x in [{world.x_min:g}, "
                                  f"{world.x_max:g}], y in [{world.y_min:g}, {world.y_max:g}]")
        for name in ("eval_a_starts", "eval_b_starts"):
            starts = getattr(self.episode, name)
            if len(starts) != self.n_uavs:
                raise ConfigError(f"episode.{name}: got {len(starts)} points; allowed: one per UAV "
                                  f"({self.n_uavs}, from hotspots.centres)")
            for i, point in enumerate(starts):
                if not world.contains(point):
                    raise ConfigError(f"episode.{name}[{i}]: got {point}; allowed: a point inside the "
                                      f"area x in [{world.x_min:g}, {world.x_max:g}], "
                                      f"y in [{world.y_min:g}, {world.y_max:g}]")
        if self.channel.model == "uma_av" and not 22.5 < self.uavs.height <= 100.0:
            raise ConfigError(f"uavs.height: got {self.uavs.height:g}; allowed for channel.model "
                              "'uma_av': above 22.5 m and at most 100 m (TR 36.777 UMa-AV)")
        if hot.ue_height <= self.channel.environment_height:
            raise ConfigError(f"hotspots.ue_height: got {hot.ue_height:g}; allowed: above "
                              f"channel.environment_height = {self.channel.environment_height:g} m")
        if self.n_ues > 5000:
            raise ConfigError(f"hotspots.ues_per_hotspot: {self.n_ues} UEs in all; allowed: at most 5000")
