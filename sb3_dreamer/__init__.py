"""sb3-dreamer: DreamerV3 with the Stable-Baselines3 API, and reward-free continual adaptation."""

from sb3_dreamer import presets
from sb3_dreamer.dreamer import DreamerV3
from sb3_dreamer.policies import CnnPolicy, DreamerPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["CnnPolicy", "DreamerPolicy", "DreamerV3", "MlpPolicy", "MultiInputPolicy", "presets"]
__version__ = "0.2.0"
