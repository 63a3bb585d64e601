"""What erlvlm needs of Gymnasium when ``gymnasium`` is not installed: a Box space, the Env and
Wrapper bases with Gymnasium's seeding semantics. With gymnasium importable, erlvlm uses
Gymnasium's own classes instead (see envs.py)."""
import numpy as np


def np_random(seed=None):
    """A generator and its seed, as ``gymnasium.utils.seeding.np_random`` makes them."""
    if seed is not None and not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
    seed_seq = np.random.SeedSequence(None if seed is None else int(seed))
    return np.random.Generator(np.random.PCG64(seed_seq)), seed_seq.entropy


class Box:
    """A box in R^n (``gymnasium.spaces.Box``'s contract: shape, dtype, low, high, contains,
    sample, seed)."""

    def __init__(self, low, high, shape=None, dtype=np.float32, seed=None):
        self.dtype = np.dtype(dtype)
        if shape is None:
            shape = np.shape(low) if np.ndim(low) else np.shape(high)
        self._shape = tuple(int(s) for s in shape)
        self.low = np.full(self._shape, low, dtype=self.dtype) if np.ndim(low) == 0 else np.asarray(low, self.dtype).copy()
        self.high = np.full(self._shape, high, dtype=self.dtype) if np.ndim(high) == 0 else np.asarray(high, self.dtype).copy()
        if self.low.shape != self._shape or self.high.shape != self._shape:
            raise ValueError(f"Box: low {self.low.shape} and high {self.high.shape} do not match shape {self._shape}")
        self.bounded_below = np.isfinite(self.low)
        self.bounded_above = np.isfinite(self.high)
        self._np_random = None
        if seed is not None:
            self.seed(seed)

    @property
    def shape(self):
        return self._shape

    @property
    def np_random(self):
        if self._np_random is None:
            self.seed()
        return self._np_random

    def seed(self, seed=None):
        self._np_random, entropy = np_random(seed)
        return [entropy]

    def is_bounded(self, manner="both"):
        below, above = bool(np.all(self.bounded_below)), bool(np.all(self.bounded_above))
        return {"both": below and above, "below": below, "above": above}[manner]

    def sample(self):
        rng = self.np_random
        both = self.bounded_below & self.bounded_above
        out = np.empty(self._shape, dtype=np.float64)
        out[both] = rng.uniform(self.low[both], self.high[both])
        only_low = self.bounded_below & ~self.bounded_above
        out[only_low] = self.low[only_low] + rng.exponential(size=only_low.sum())
        only_high = ~self.bounded_below & self.bounded_above
        out[only_high] = self.high[only_high] - rng.exponential(size=only_high.sum())
        neither = ~self.bounded_below & ~self.bounded_above
        out[neither] = rng.normal(size=neither.sum())
        return out.astype(self.dtype)

    def contains(self, x):
        if not isinstance(x, np.ndarray):
            try:
                x = np.asarray(x, dtype=self.dtype)
            except (ValueError, TypeError):
                return False
        return bool(np.can_cast(x.dtype, self.dtype) and x.shape == self._shape
                    and np.all(x >= self.low) and np.all(x <= self.high))

    __contains__ = contains

    def __eq__(self, other):
        return (isinstance(other, Box) and self._shape == other._shape and self.dtype == other.dtype
                and np.array_equal(self.low, other.low) and np.array_equal(self.high, other.high))

    def __repr__(self):
        return f"Box({self.low.min()}, {self.high.max()}, {self._shape}, {self.dtype})"


class _Seeded:
    """What Gymnasium's Env and VectorEnv share: ``np_random`` made from entropy on first use,
    ``unwrapped``, and closing as a context manager."""

    _np_random = None
    _np_random_seed = None

    @property
    def np_random(self):
        if self._np_random is None:
            self._np_random, self._np_random_seed = np_random()
        return self._np_random

    @np_random.setter
    def np_random(self, value):
        self._np_random, self._np_random_seed = value, -1

    @property
    def np_random_seed(self):
        _ = self.np_random  # made on first use
        return self._np_random_seed

    @property
    def unwrapped(self):
        return self

    def __enter__(self):
        return self

    def __exit__(self, *args):
        self.close()
        return False


class Env(_Seeded):
    """``gymnasium.Env``'s attributes and seeding: ``reset(seed=s)`` remakes ``np_random``
    from ``s``."""

    metadata = {"render_modes": []}
    render_mode = None
    spec = None

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._np_random, self._np_random_seed = np_random(seed)

    def close(self):
        pass

    def __str__(self):
        return f"<{type(self).__name__} instance>"


class Wrapper(Env):
    """``gymnasium.Wrapper``: forwards everything it does not change to ``env``."""

    def __init__(self, env):
        self.env = env

    def reset(self, *, seed=None, options=None):
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        return self.env.step(action)

    def render(self):
        return self.env.render()

    def close(self):
        return self.env.close()

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.env, name)


# The attributes a wrapper reads from the env it wraps (gymnasium.Wrapper's properties).
for _name in ("observation_space", "action_space", "metadata", "render_mode", "spec", "np_random"):
    setattr(Wrapper, _name, property(lambda self, name=_name: getattr(self.env, name)))
Wrapper.unwrapped = property(lambda self: self.env.unwrapped)
del _name


class VectorEnv(_Seeded):
    """``gymnasium.vector.VectorEnv``'s attributes and seeding."""

    metadata = {}
    render_mode = None
    spec = None
    closed = False

    def close(self, **kwargs):
        if not self.closed:
            self.close_extras(**kwargs)
        self.closed = True

    def close_extras(self, **kwargs):
        pass
