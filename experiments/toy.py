"""``PointReach``: the toy task of the examples (the ``quick`` protocol) and of the agent's tests."""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class PointReach(gym.Env):
    """Drive a point on a line to a random target at 10 Hz; 20-step (2 s) episodes.

    Reward ``-|x - target|`` per step; ``info["progress"]`` is ``exp(-|x - target|)``, so an
    episode's progress is about 0.9 for a good policy, 0.63 for standing still and under 0.3 for
    one that drives away (a random policy's return is about -12 per episode, a good one's about
    -3). ``gain`` is how far a full action moves the point per step; the ``"reversed_motor"``
    failure flips its sign, and tests change it for other dynamics (a weaker motor).

    With ``randomize`` (pre-training, like the Newton tasks' domain randomisation) each episode
    starts the point at U(-2, 2) and scales the gain by U(2/3, 4/3), and each step pushes the
    point by U(-0.5, 0.5) with probability 0.2. Without pushes a world model predicts every state
    from the actions alone and learns to ignore the observations, so its posterior would not
    notice a failure; without the random starts its reward head never sees the far ends of the
    line, and a reward-free agent that reaches them there believes it is doing well. Without it
    the point starts at 0 with the nominal gain, and no step is pushed.

    ``episode_length`` steps make an episode; ``dict_obs`` puts the observation under the key
    ``"state"`` of a Dict space; ``control_dt`` is the seconds per step that adaptation and
    progress tracking read (None: the env exposes no ``control_dt``, for tests of code that
    needs one).
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, gain: float = 0.3, randomize: bool = False, episode_length: int = 20,
                 dict_obs: bool = False, control_dt: float | None = 0.1) -> None:
        self.nominal_gain = gain
        self.gain = gain
        self.randomize = randomize
        self.episode_length = episode_length
        self.dict_obs = dict_obs
        if control_dt is not None:
            self.control_dt = control_dt
        box = spaces.Box(-2.0, 2.0, (2,), np.float32)
        self.observation_space = spaces.Dict({"state": box}) if dict_obs else box
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _obs(self) -> np.ndarray | dict[str, np.ndarray]:
        obs = np.array([self.x, self.target], np.float32)
        return {"state": obs} if self.dict_obs else obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.t = 0
        self.target = float(self.np_random.uniform(-1.0, 1.0))
        self.x = float(self.np_random.uniform(-2.0, 2.0)) if self.randomize else 0.0
        scale = self.np_random.uniform(2.0 / 3.0, 4.0 / 3.0) if self.randomize else 1.0
        self.gain = self.nominal_gain * scale
        return self._obs(), {}

    def step(self, action):
        action = float(np.asarray(action).reshape(-1)[0])
        if not np.isfinite(action):
            raise ValueError(f"action must be finite, got {action}")
        push = self.np_random.uniform(-0.5, 0.5) if self.randomize and self.np_random.random() < 0.2 else 0.0
        self.x = float(np.clip(self.x + self.gain * np.clip(action, -1.0, 1.0) + push, -2.0, 2.0))
        self.t += 1
        distance = abs(self.x - self.target)
        return self._obs(), -distance, False, self.t >= self.episode_length, {"progress": float(np.exp(-distance))}


class PixelPointReach(PointReach):
    """:class:`PointReach` seen through a ``size`` x ``size`` RGB camera (channel-last uint8).

    The line runs across the image: the point is a red and the target a green blob over the
    columns, one pixel wide (a Gaussian of std one column), so their positions are readable to a
    fraction of a column. One frame holds the whole state, as the vector observation does.
    """

    def __init__(self, size: int = 16, **kwargs) -> None:
        super().__init__(**kwargs)
        if kwargs.get("dict_obs"):
            raise ValueError("PixelPointReach observes an image only; dict_obs is not supported")
        self.size = size
        self.observation_space = spaces.Box(0, 255, (size, size, 3), np.uint8)
        self._columns = np.arange(size, dtype=np.float64)

    def _blob(self, x: float) -> np.ndarray:
        center = (x + 2.0) / 4.0 * (self.size - 1)
        return np.exp(-0.5 * (self._columns - center) ** 2)

    def _obs(self) -> np.ndarray:
        image = np.zeros((self.size, self.size, 3), np.uint8)
        image[..., 0] = np.round(255.0 * self._blob(self.x))
        image[..., 1] = np.round(255.0 * self._blob(self.target))
        return image
