"""``experiments.task_baselines`` returns and ``experiments.scripted_rover``'s command line (CPU)."""

from __future__ import annotations

import re

import numpy as np

from experiments import scripted_rover, task_baselines


def test_returns_cover_the_degraded_robot_with_the_options_given():
    """On orbital navigation zero action fires no thruster, so the failure cannot change its return;
    the scripted controller's return does change, and an option reaches every env."""
    returns = task_baselines.reference_returns("OrbitalNavigation-v0", 4, 0, options={"episode_steps": 50})
    assert set(returns) == {"zero", "random", "scripted", "zero, degraded", "scripted, degraded"}
    np.testing.assert_allclose(returns["zero, degraded"], returns["zero"])
    assert not np.allclose(returns["scripted, degraded"], returns["scripted"])
    longer = task_baselines.reference_returns("OrbitalNavigation-v0", 4, 0, options={"episode_steps": 100})
    assert abs(longer["zero"]).sum() > abs(returns["zero"]).sum()


def test_scripted_rover_reports_its_speed_along_the_line(capsys):
    scripted_rover.main(["--worlds", "2", "--seconds", "8", "--drive", "1.0", "--option", "terrain='flat'",
                         "--option", "decimation=8"])
    speeds = [float(s) for s in re.findall(r"speed along the line (\S+) m/s", capsys.readouterr().out)]
    assert len(speeds) == 2 and speeds[0] > 0.15, speeds  # nominal at full drive: about 0.22 m/s


def test_the_rover_has_no_failure_aware_reference_and_the_table_says_so():
    scores = task_baselines.reference_scores("PlanetaryTraversal-v0", 2, 0, names=("aware",))
    assert np.isnan(scores["aware"])
    table = task_baselines.markdown({"PlanetaryTraversal-v0": {**dict.fromkeys(task_baselines.POLICIES, 0.5),
                                                              "aware": scores["aware"]}}, 2)
    assert table.strip().splitlines()[-1].endswith("| 0.500 | none |")
