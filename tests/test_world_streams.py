"""Per-world seed streams: a batch of B worlds seeded per world is, bit for bit, B single worlds seeded
seed + b, over episode ends; the default (one generator per concern for the batch) draws for all
worlds at once, as before."""

from __future__ import annotations

import numpy as np
import pytest

from uav_marl import World, make_config
from uav_marl.config import ConfigError
from uav_marl.core.streams import Stream, world_streams
from uav_marl.core.world import MEMORY_LIMIT_BYTES, PHYSICS_FIELDS, STREAMS, memory_estimate

EVERYTHING_RANDOM = dict(hotspots__ue_jitter_std=3.0, observation__aoa_noise_deg=7.0, uavs__wind_coupling="drag",
                         uavs__initial_speed=2.0, observation__position_source="dead_reckoning")


def fields(world: World, step) -> dict[str, np.ndarray]:
    out = {name: getattr(step, name) for name in ("observation", "reward", *PHYSICS_FIELDS)}
    out["state"] = world.state(step)
    return out


@pytest.mark.parametrize(("overrides", "steps"), [
    ({}, 40),  # i.i.d. fading: one world's blocks of 32 steps, then of 9
    (dict(channel__fading_sampler="trace"), 6),
    (dict(EVERYTHING_RANDOM, channel__fading_sampler="trace"), 6),
    (dict(EVERYTHING_RANDOM, channel__los="expected"), 6),
])
def test_per_world_batch_is_b_single_worlds_bit_for_bit(overrides, steps):
    config, worlds, seed = make_config(max_cycles=steps, **overrides), 4, 21
    batch = World(config, worlds, seeding="per_world")
    singles = [World(config) for _ in range(worlds)]
    actions = np.random.default_rng(0).uniform(-1.2, 1.2, (3 * steps, worlds, config.n_uavs, 2))
    t = 0
    for episode in range(3):  # the resets after the first continue every world's generators
        step = batch.reset(seed=seed if episode == 0 else None)
        alone = [world.reset(seed=seed + b if episode == 0 else None) for b, world in enumerate(singles)]
        while True:
            expected = [fields(world, s) for world, s in zip(singles, alone, strict=True)]
            for name, value in fields(batch, step).items():
                assert np.array_equal(value, np.concatenate([e[name] for e in expected])), (episode, step.t, name)
            if step.truncated:
                break
            step = batch.step(actions[t])
            alone = [world.step(actions[t, b:b + 1]) for b, world in enumerate(singles)]
            t += 1


def test_batch_seeding_draws_for_all_worlds_from_one_generator_per_concern():
    config = make_config(max_cycles=4)
    world = World(config, batch_size=5)
    world.reset(seed=8)
    children = np.random.SeedSequence(8).spawn(len(STREAMS))
    scenario = np.random.default_rng(children[STREAMS.index("scenario")])
    assert np.array_equal(world.position, scenario.uniform(world.low, world.high, size=(5, config.n_uavs, 2)))
    los = np.random.default_rng(children[STREAMS.index("los")])
    assert np.array_equal(world.channel.los_mode.draw, los.random(world.channel.link_shape))
    assert not world.rng["scenario"].per_world and World(config, 5, seeding="per_world").reset(seed=8).t == 0


def test_streams_draw_per_world_parts_in_one_worlds_shape():
    per_world = Stream([np.random.default_rng(b) for b in range(3)])
    drawn = per_world.random((2, 3, 4), axis=1)
    assert np.array_equal(drawn[:, 1], np.random.default_rng(1).random((2, 1, 4))[:, 0])
    pair = per_world.draw(lambda generator, worlds: (generator.standard_normal((worlds.stop - worlds.start, 2)),
                                                     np.full((1, 1), worlds.start)), 3)
    assert pair[0].shape == (3, 2) and pair[1].ravel().tolist() == [0, 1, 2]
    assert np.array_equal(Stream(np.random.default_rng(4)).uniform(0.0, 2.0, (3, 2)),
                          np.random.default_rng(4).uniform(0.0, 2.0, (3, 2)))
    with pytest.raises(ValueError, match="got a draw for 2 worlds; this stream has one generator for each of 3"):
        per_world.standard_normal((2, 5))
    streams = world_streams(STREAMS, "per_world", 2, seed=None)  # fresh entropy: worlds differ
    assert streams["wind"].generators[0].random() != streams["wind"].generators[1].random()


def test_seeding_is_checked_and_per_world_memory_counts_every_worlds_sampler():
    with pytest.raises(ValueError, match="seeding: got 'shared'; allowed: 'batch', 'per_world'"):
        World(seeding="shared")
    config = make_config()
    assert memory_estimate(config, 4096) < MEMORY_LIMIT_BYTES  # blocks of 2^20 gains for the whole batch
    with pytest.raises(ConfigError, match=r"about 4\.6 GiB for batch_size=4096"):  # 32 steps of blocks per world
        World(config, 4096, seeding="per_world")


def test_a_world_saved_before_the_streams_continues_its_generators():
    config = make_config(max_cycles=8)
    world, reference = World(config, 2), World(config, 2)
    world.reset(seed=3)
    reference.reset(seed=3)
    state = dict(world.__dict__)
    state["rng"] = {name: stream.generator for name, stream in state.pop("rng").items()}  # plain generators
    del state["seeding"]
    old = World.__new__(World)
    old.__setstate__(state)
    actions = np.zeros((2, config.n_uavs, 2))
    assert np.array_equal(old.step(actions).observation, reference.step(actions).observation)
    assert old.seeding == "batch" and isinstance(old.rng["fading"], Stream)
