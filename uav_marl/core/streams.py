"""Where B worlds' random numbers come from: one generator per concern for the whole batch, or one per world.

`World` holds one `Stream` per random concern (`uav_marl.core.world.STREAMS`). Every draw site
asks its stream for an array with the B worlds on one axis, so each formula is written once,
for the batch:

- ``seeding="batch"`` (the default): the stream holds one generator that draws for all B worlds
  at once (``generator.random((B, ...))``). World b's numbers depend on B and on the other worlds.
- ``seeding="per_world"``: the stream holds one generator per world, and world b's part of every
  draw comes from generator b with the shape one world draws (B = 1 on the worlds' axis), in the
  order one world draws them. World b of a batch seeded per world is then, bit for bit, a single
  `World` seeded with world b's seed; the batch costs B generator calls per draw site instead of one.

A `Stream` draws like a `numpy.random.Generator` for the common calls (`random`, `standard_normal`,
`uniform`, with the worlds on axis 0 unless ``axis=`` says otherwise), so the core's functions
take either; anything else is a `Stream.draw` of a function of (generator, worlds), which also
keeps whole samplers (a wind component, a fading trace) per world. `as_stream` makes a
`Stream` of a plain generator.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal, TypeVar, get_args

import numpy as np

Seeding = Literal["batch", "per_world"]
SEEDINGS: tuple[str, ...] = get_args(Seeding)
"""How a `World`'s generators are laid out (see the module docstring)."""

Drawn = TypeVar("Drawn", np.ndarray, tuple[np.ndarray, ...])
Size = int | tuple[int, ...]


class Stream:
    """One random concern's generators for B worlds (see the module docstring).

    Args:
        generators: one generator, which draws for every world at once, or a sequence of one
            generator per world.
    """

    def __init__(self, generators: np.random.Generator | Sequence[np.random.Generator]) -> None:
        self.per_world = not isinstance(generators, np.random.Generator)
        """Whether each world draws from its own generator."""
        self.generators: tuple[np.random.Generator, ...] = (tuple(generators) if self.per_world
                                                            else (generators,))
        self.generator = None if self.per_world else generators
        """The batch's one generator (None per world)."""

    def worlds_per_draw(self, worlds: int) -> int:
        """How many of `worlds` worlds one generator call draws for: all of them, or 1 per world."""
        return 1 if self.per_world else worlds

    def draw(self, sample: Callable[[np.random.Generator, slice], Drawn], worlds: int, axis: int = 0) -> Drawn:
        """`sample(generator, part)` for all `worlds` worlds, the worlds on `axis` of the result.

        `sample` draws for the worlds of the slice `part` (all of them from the batch's generator,
        or world b alone from generator b) and returns an array, or a tuple of arrays, with those
        worlds on `axis`; per world, the parts (of one shape) are laid side by side there.

        Raises:
            ValueError: when `worlds` is not the number of per-world generators.
        """
        if not self.per_world:
            return sample(self.generator, slice(0, worlds))
        self._check(worlds)
        first = sample(self.generators[0], slice(0, 1))
        parts = first if isinstance(first, tuple) else (first,)
        # Every world's part has the first's shape: each is copied into place as it is drawn.
        outs = tuple(np.empty((*part.shape[:axis], worlds * part.shape[axis], *part.shape[axis + 1:]), part.dtype)
                     for part in parts)
        for b, generator in enumerate(self.generators):
            drawn = parts if b == 0 else sample(generator, slice(b, b + 1))
            for out, part in zip(outs, drawn if isinstance(drawn, tuple) else (drawn,), strict=True):
                size = part.shape[axis]
                out[(slice(None),) * axis + (slice(b * size, (b + 1) * size),)] = part
        return outs if isinstance(first, tuple) else outs[0]

    def random(self, size: Size, dtype: type = np.float64, axis: int = 0) -> np.ndarray:
        """Uniform [0, 1) of shape `size`, the worlds on `axis` (as ``Generator.random``)."""
        if not self.per_world:
            return self.generator.random(size, dtype)
        return self._fill(lambda generator, out: generator.random(dtype=dtype, out=out), size, dtype, axis)

    def standard_normal(self, size: Size, axis: int = 0) -> np.ndarray:
        """Standard normal of shape `size`, the worlds on `axis` (as ``Generator.standard_normal``)."""
        if not self.per_world:
            return self.generator.standard_normal(size)
        return self._fill(lambda generator, out: generator.standard_normal(out=out), size, np.float64, axis)

    def uniform(self, low: float | np.ndarray, high: float | np.ndarray, size: Size, axis: int = 0) -> np.ndarray:
        """Uniform [low, high) of shape `size`, the worlds on `axis` (as ``Generator.uniform``; `low`
        and `high` broadcast against one world's shape)."""
        if not self.per_world:
            return self.generator.uniform(low, high, size)
        shape = _shape(size)
        one_world = _one_world(shape, axis)
        return self.draw(lambda generator, worlds: generator.uniform(low, high, one_world), shape[axis], axis)

    def _fill(self, sample: Callable[[np.random.Generator, np.ndarray], np.ndarray], size: Size, dtype: type,
              axis: int) -> np.ndarray:
        """Per world, an array of `size` whose world b part `sample(generator b, out)` fills: in place
        where the worlds are on axis 0 (each part is contiguous there; a generator fills only
        contiguous arrays), else by `draw`."""
        shape = _shape(size)
        if axis != 0:
            one_world = _one_world(shape, axis)
            return self.draw(lambda generator, worlds: sample(generator, np.empty(one_world, dtype)), shape[axis], axis)
        self._check(shape[0])
        out = np.empty(shape, dtype)
        for b, generator in enumerate(self.generators):
            sample(generator, out[b:b + 1])
        return out

    def _check(self, worlds: int) -> None:
        if worlds != len(self.generators):
            raise ValueError(f"Stream: got a draw for {worlds} worlds; this stream has one generator for each "
                             f"of {len(self.generators)} worlds")


RandomSource = np.random.Generator | Stream
"""What the core's draw sites take: a plain generator (drawing for every world at once) or a `Stream`."""


def _shape(size: Size) -> tuple[int, ...]:
    return (size,) if isinstance(size, int) else tuple(size)


def _one_world(shape: tuple[int, ...], axis: int) -> tuple[int, ...]:
    """`shape` with one world on `axis`."""
    return (*shape[:axis], 1, *shape[axis + 1:])


def as_stream(rng: np.random.Generator | Stream) -> Stream:
    """`rng` as a `Stream` (a plain generator draws for every world at once)."""
    return rng if isinstance(rng, Stream) else Stream(rng)


def world_streams(names: Sequence[str], seeding: Seeding, worlds: int, seed: int | None) -> dict[str, Stream]:
    """One `Stream` per name in `names`, for `worlds` worlds.

    ``"batch"``: the generators are the children of ``SeedSequence(seed)``, one per name in order.
    ``"per_world"``: world b's are those of ``SeedSequence(seed + b)``, the batch ones of a single
    world seeded with seed + b. A seed of None takes fresh entropy (for every world).
    """
    if seeding == "batch":
        children = np.random.SeedSequence(seed).spawn(len(names))
        return {name: Stream(np.random.default_rng(child)) for name, child in zip(names, children, strict=True)}
    per_world = [np.random.SeedSequence(None if seed is None else seed + b).spawn(len(names)) for b in range(worlds)]
    return {name: Stream([np.random.default_rng(children[k]) for children in per_world])
            for k, name in enumerate(names)}
