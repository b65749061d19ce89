"""Faces over the core for single-agent and parameter-shared training (`uav_marl.wrappers`)."""

from uav_marl.wrappers.batched import BatchedVecEnv
from uav_marl.wrappers.centralized import CentralizedEnv
from uav_marl.wrappers.supersuit_vec import SuperSuitVecEnv, supersuit_vec_env

__all__ = ["BatchedVecEnv", "CentralizedEnv", "SuperSuitVecEnv", "supersuit_vec_env"]
