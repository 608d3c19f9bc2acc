"""``examples/record_video.py``: side-by-side frames from the envs' ``render()``, written as GIF or MP4.

A toy env that draws its point stands in for the Newton tasks, whose renderer compiles for a minute.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from stable_baselines3.common.vec_env import DummyVecEnv

from experiments.toy import PointReach
from tests.example_scripts import load_example

record_video = load_example("record_video")
LABEL_HEIGHT, record, write = record_video.LABEL_HEIGHT, record_video.record, record_video.write


class DrawnPointReach(PointReach):
    """PointReach that renders its point as a white column on a 32 x 24 image."""

    metadata = {"render_modes": ["rgb_array"]}
    render_mode = "rgb_array"

    def render(self) -> np.ndarray:
        image = np.zeros((24, 32, 3), np.uint8)
        image[:, int(np.clip((self.x + 2.0) / 4.0 * 31, 0, 31))] = 255
        return image


class Push:
    """Always the same action."""

    def __init__(self, action: float) -> None:
        self.action = action

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.full((len(observation), 1), self.action, np.float32), None


def test_frames_show_both_robots_side_by_side_and_become_a_gif(tmp_path):
    envs = {"nominal": DummyVecEnv([DrawnPointReach]), "broken": DummyVecEnv([lambda: DrawnPointReach(gain=-0.3)])}
    frames = record(envs, {"nominal": Push(1.0), "broken": Push(1.0)}, steps=6, stride=3, size=(40, 30))
    assert len(frames) == 3 and frames[0].shape == (30 + LABEL_HEIGHT, 80, 3)
    column = frames[-1][:30].max(axis=(0, 2)).nonzero()[0]  # the drawn points moved apart
    left, right = column[column < 40], column[column >= 40] - 40
    assert left.mean() > right.mean() + 10
    path = write(frames, tmp_path / "video.gif", fps=5)
    with Image.open(path) as gif:
        assert gif.n_frames == 3 and gif.size == (80, 30 + LABEL_HEIGHT)


def test_mp4_and_bad_input(tmp_path):
    frames = [np.zeros((16, 16, 3), np.uint8)] * 2
    with pytest.raises(ValueError, match=r"unknown video format '\.avi'"):
        write(frames, tmp_path / "video.avi", fps=5)
    with pytest.raises(ValueError, match="not an RGB array"):
        record({"toy": DummyVecEnv([PointReach])}, {"toy": Push(0.0)}, steps=1, stride=1)
    with pytest.raises(ValueError, match="same labels"):
        record({"toy": DummyVecEnv([DrawnPointReach])}, {"other": Push(0.0)}, steps=1, stride=1)
    pytest.importorskip("imageio_ffmpeg")
    assert write(frames, tmp_path / "video.mp4", fps=5).stat().st_size > 0


def test_record_video_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        record_video.main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--task" in out and "--progress-bar" in out


def test_a_progress_bar_leaves_the_frames_as_they_are():
    def frames(progress_bar: bool) -> list[np.ndarray]:
        envs = {"nominal": DummyVecEnv([DrawnPointReach]), "broken": DummyVecEnv([lambda: DrawnPointReach(gain=-0.3)])}
        for env in envs.values():
            env.seed(0)
        return record(envs, {"nominal": Push(1.0), "broken": Push(1.0)}, steps=4, stride=2, progress_bar=progress_bar)

    plain, shown = frames(False), frames(True)
    assert len(plain) == len(shown) == 3 and all(np.array_equal(a, b) for a, b in zip(plain, shown))
