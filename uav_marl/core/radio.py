"""SINR, rates and the radio metrics (paper eqs. 6-9, SPEC section 5).

UE arrays are laid out (B, H, N): world, hotspot (= serving UAV), UE within the hotspot.
"""

from __future__ import annotations

import math

import numpy as np

from uav_marl.core.geometry import norm2d

LN2 = math.log(2.0)


def link_weights(n_uavs: int) -> np.ndarray:
    """0/1 weights (H, 1, 2, D) that pick, for hotspot h, the serving UAV (row 0) and the
    interfering UAVs (row 1): UAV d serves hotspot d, all others interfere (full reuse)."""
    serving = np.eye(n_uavs)[:, None, :]
    return np.stack((serving, 1.0 - serving), axis=2)


def effective_sinr(rx_mw: np.ndarray, fading: np.ndarray | None, noise_mw: float,
                   weights: np.ndarray) -> np.ndarray:
    """Effective SINR per UE (B, H, N), linear: the mean over PRBs of the per-PRB SINR (eq. 8).

    Power and noise are both spread evenly over the band, so before fading the per-PRB SINR
    equals the wideband ratio.

    Args:
        rx_mw: mean received power per link (B, H, N, D) in mW.
        fading: unit-mean power gains (B, H, N, D, K), or None for no fast fading.
        noise_mw: noise power over the band (mW).
        weights: `link_weights` of the UAV count.
    """
    split = rx_mw[..., None, :] * weights  # (B, H, N, 2, D)
    if fading is None:
        signal, interference = np.moveaxis(split.sum(axis=-1), -1, 0)
        return signal / (interference + noise_mw)
    # Signal and interference are summed separately (one matmul), not as total minus signal,
    # which would cancel catastrophically in float32 when the signal dominates.
    dtype = fading.dtype
    per_link = np.matmul(split.astype(dtype), fading)  # (B, H, N, 2, K)
    signal, interference = per_link[..., 0, :], per_link[..., 1, :]
    interference += dtype.type(noise_mw)  # in place: no fresh (B, H, N, K) temporaries
    np.divide(signal, interference, out=interference)
    return np.add.reduce(interference, axis=-1).astype(np.float64) * (1.0 / fading.shape[-1])


def sinr_db(sinr: np.ndarray) -> np.ndarray:
    """SINR in dB, finite even for a zero SINR."""
    return 10.0 * np.log10(np.maximum(sinr, 1e-30))


def ue_rates_mbps(sinr: np.ndarray, bandwidth_mhz: float) -> np.ndarray:
    """Per-UE rate R_u = (B / U_d) log2(1 + SINR) in Mbps (eq. 8), round-robin over U_d UEs.

    `sinr` is (B, H, N); U_d = N, the UEs of the serving UAV.
    """
    return np.log1p(sinr) * (bandwidth_mhz / sinr.shape[-1] / LN2)


def fair_rate_per_uav(rates_mbps: np.ndarray, floor_mbps: float) -> np.ndarray:
    """Each UAV's share of R_fair: sum over its UEs of log10(R_u), (B, H). Rates are floored."""
    return np.log10(np.maximum(rates_mbps, floor_mbps)).sum(axis=-1)


def fair_rate_from_shares(shares: np.ndarray) -> np.ndarray:
    """R_fair per world (B,) from the UAVs' shares (B, H) of `fair_rate_per_uav`."""
    return shares.sum(axis=-1)


def fair_rate(rates_mbps: np.ndarray, floor_mbps: float) -> np.ndarray:
    """R_fair = sum over all UEs of log10(R_u [Mbps]) (eq. 9), per world (B,).

    Eq. 9 is written once: `fair_rate_per_uav` sums each UAV's UEs, `fair_rate_from_shares`
    the UAVs; the World and the position oracle both go through them.
    """
    return fair_rate_from_shares(fair_rate_per_uav(rates_mbps, floor_mbps))


def sum_throughput_mbps(rates_mbps: np.ndarray) -> np.ndarray:
    """Sum of UE rates per world (B,) from rates (B, ...)."""
    return rates_mbps.reshape(rates_mbps.shape[0], -1).sum(axis=-1)


def rate_percentile(rates_mbps: np.ndarray, q: float) -> np.ndarray:
    """q-th percentile (linear interpolation) of the UE rates of each world, (B,)."""
    return np.percentile(rates_mbps.reshape(rates_mbps.shape[0], -1), q, axis=-1)


def jain_index(rates_mbps: np.ndarray) -> np.ndarray:
    """Jain's fairness index (sum x)^2 / (n sum x^2) per world; 1 when all rates are zero."""
    x = rates_mbps.reshape(rates_mbps.shape[0], -1)
    squares = (x * x).sum(axis=-1)
    safe = np.where(squares > 0.0, squares, 1.0)
    return np.where(squares > 0.0, x.sum(axis=-1) ** 2 / (x.shape[-1] * safe), 1.0)


def service_availability(rates_mbps: np.ndarray, sinr_db_values: np.ndarray,
                         rate_threshold_mbps: float, sinr_threshold_db: float) -> np.ndarray:
    """Share of UEs served (rate and SINR both at or above their thresholds), per world (B,)."""
    served = (rates_mbps >= rate_threshold_mbps) & (sinr_db_values >= sinr_threshold_db)
    return served.reshape(served.shape[0], -1).mean(axis=-1)


def hotspot_distance(uav_positions: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Horizontal distance of each UAV to the centre of the hotspot it serves, (B, D)."""
    return norm2d(uav_positions - centres)
