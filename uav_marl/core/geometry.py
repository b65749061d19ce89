"""Planar geometry shared by the core: the action mappings, area clipping, reflection, discs."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from uav_marl.config import Registry, WorldConfig
from uav_marl.core.streams import RandomSource


def clip(x: np.ndarray, low: np.ndarray | float, high: np.ndarray | float) -> np.ndarray:
    """Elementwise clip; two ufunc calls are several times cheaper than np.clip on small arrays."""
    return np.minimum(np.maximum(x, low), high)


def norm2d(vectors: np.ndarray) -> np.ndarray:
    """Length of 2-D vectors (..., 2); sqrt(x^2 + y^2) is ~3x faster than np.hypot here."""
    x, y = vectors[..., 0], vectors[..., 1]
    return np.sqrt(x * x + y * y)


def cap_length(vectors: np.ndarray, limit: float) -> np.ndarray:
    """2-D vectors (..., 2) shortened, where longer, to length `limit` (direction kept)."""
    return vectors * np.minimum(1.0, limit / np.maximum(norm2d(vectors), 1e-12))[..., None]


def link_distances(uav_positions: np.ndarray, ue_positions: np.ndarray, height_gap: float) -> tuple[np.ndarray, ...]:
    """2-D and 3-D distances (B, H, N, D) from UEs (B, H, N, 2) to UAVs (B, D, 2) a height gap above.

    x and y are kept apart: broadcasting (B, H, N, 1) against (B, 1, 1, D) writes contiguous
    output, several times faster than one (B, H, N, D, 2) difference.
    """
    position = uav_positions[:, None, None, :, :]
    dx = ue_positions[..., 0, None] - position[..., 0]
    dy = ue_positions[..., 1, None] - position[..., 1]
    squared = dx * dx + dy * dy
    return np.sqrt(squared), np.sqrt(squared + height_gap * height_gap)


@dataclass(frozen=True)
class ActionMapping:
    """How policy outputs in [-1, 1]^2 become displacements (m), and back.

    `to_move` gets actions already clipped to [-1, 1] and r_max; `to_action` gets float64
    displacements and r_max and returns the action that commands them (longer ones capped).
    """

    to_move: Callable[[np.ndarray, float], np.ndarray]
    to_action: Callable[[np.ndarray, float], np.ndarray]

    def move(self, actions: np.ndarray, r_max: float) -> np.ndarray:
        """Displacements (..., 2) of actions (..., 2); out-of-range values are clipped first."""
        return self.to_move(clip(actions, -1.0, 1.0), r_max)

    def action(self, moves: np.ndarray, r_max: float) -> np.ndarray:
        """The actions (..., 2) that command `moves` (..., 2)."""
        return self.to_action(np.asarray(moves, dtype=np.float64), r_max)


ACTION_MAPPINGS: Registry[ActionMapping] = Registry("uavs.action_mapping")
"""Action mappings by the name of ``uavs.action_mapping``."""


def _polar_move(a: np.ndarray, r_max: float) -> np.ndarray:
    heading = np.pi * a[..., 0]
    distance = (0.5 * r_max) * (a[..., 1] + 1.0)
    moves = np.empty(a.shape)
    moves[..., 0] = distance * np.cos(heading)
    moves[..., 1] = distance * np.sin(heading)
    return moves


def _polar_action(moves: np.ndarray, r_max: float) -> np.ndarray:
    distance = np.minimum(norm2d(moves), r_max)
    heading = np.arctan2(moves[..., 1], moves[..., 0])
    return np.stack((heading / np.pi, 2.0 * distance / r_max - 1.0), axis=-1)


def _cartesian_move(a: np.ndarray, r_max: float) -> np.ndarray:
    return cap_length(r_max * a, r_max)


def _cartesian_action(moves: np.ndarray, r_max: float) -> np.ndarray:
    return cap_length(moves, r_max) / r_max


def _disc_move(a: np.ndarray, r_max: float) -> np.ndarray:
    squared = a * a
    moves = np.empty(a.shape)
    moves[..., 0] = a[..., 0] * np.sqrt(1.0 - 0.5 * squared[..., 1])
    moves[..., 1] = a[..., 1] * np.sqrt(1.0 - 0.5 * squared[..., 0])
    return r_max * moves


def _disc_action(moves: np.ndarray, r_max: float) -> np.ndarray:
    """The inverse elliptical grid mapping (Fong 2015)."""
    u, v = np.moveaxis(cap_length(moves, r_max) / r_max, -1, 0)
    root2 = 2.0 * math.sqrt(2.0)
    across = u * u - v * v

    def half_difference(base: np.ndarray, w: np.ndarray) -> np.ndarray:
        return 0.5 * (np.sqrt(np.maximum(base + root2 * w, 0.0)) - np.sqrt(np.maximum(base - root2 * w, 0.0)))

    return np.stack((half_difference(2.0 + across, u), half_difference(2.0 - across, v)), axis=-1)


ACTION_MAPPINGS.register("polar", ActionMapping(_polar_move, _polar_action))
ACTION_MAPPINGS.register("cartesian", ActionMapping(_cartesian_move, _cartesian_action))
ACTION_MAPPINGS.register("disc", ActionMapping(_disc_move, _disc_action))


def action_to_move(actions: np.ndarray, r_max: float, mapping: str = "polar") -> np.ndarray:
    """Map policy outputs in [-1, 1]^2 to displacements (SPEC section 2).

    'polar' (the paper): ``a[..., 0]`` maps linearly to the heading beta in [-180, 180)
    degrees (east = 0, counter-clockwise) and ``a[..., 1]`` to the distance r in [0, r_max].
    'cartesian': the move is ``a r_max``, shortened to length r_max. 'disc': the square is
    mapped onto the disc of radius r_max by the elliptical grid mapping
    ``(a0 sqrt(1 - a1^2 / 2), a1 sqrt(1 - a0^2 / 2))``: the square's edge goes to the circle, so a
    tanh policy reaches full speed with one saturated component and steers with the other
    (under 'cartesian' both saturate and the heading sticks to a diagonal). Out-of-range values
    are clipped; callers reject non-finite actions before this. Other mappings can be added to
    `ACTION_MAPPINGS`.

    Args:
        actions: array (..., 2).
        r_max: largest displacement (m).
        mapping: a name in `ACTION_MAPPINGS` ('polar', 'cartesian', 'disc').

    Returns:
        Displacements (..., 2) in metres.

    Raises:
        ConfigError: for an unknown mapping.
    """
    return ACTION_MAPPINGS[mapping].move(actions, r_max)


def move_to_action(moves: np.ndarray, r_max: float, mapping: str = "polar") -> np.ndarray:
    """Inverse of `action_to_move`: the action that commands `moves` (longer moves are capped)."""
    return ACTION_MAPPINGS[mapping].action(moves, r_max)


def area_bounds(world: WorldConfig, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (2,) of the area shrunk by `margin`."""
    low = np.array([world.x_min + margin, world.y_min + margin])
    high = np.array([world.x_max - margin, world.y_max - margin])
    return low, high


def reflect(positions: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Fold free-flight coordinates back into [low, high] as a point bouncing off the edges.

    Works for any overshoot (a triangle wave), so a fast mover never escapes.
    """
    span = high - low
    unfolded = (positions - low) / span
    bounces = np.floor(unfolded)
    frac = unfolded - bounces
    odd = np.mod(bounces, 2.0) == 1.0
    return np.where(odd, high - frac * span, low + frac * span)


def sample_disc(rng: RandomSource, shape: tuple[int, ...], radius: float) -> np.ndarray:
    """Points uniform in a disc of `radius` around the origin, array shape + (2,) (a `Stream`'s
    worlds on axis 0)."""
    r = radius * np.sqrt(rng.random(shape))
    theta = 2.0 * np.pi * rng.random(shape)
    return np.stack((r * np.cos(theta), r * np.sin(theta)), axis=-1)


def unit_vector(angle_rad: np.ndarray) -> np.ndarray:
    """(cos, sin) of angles, shape + (2,)."""
    return np.stack((np.cos(angle_rad), np.sin(angle_rad)), axis=-1)
