"""``experiments.task_baselines`` returns and ``experiments.scripted_rover``'s command line (CPU)."""

from __future__ import annotations

import re

import numpy as np

from experiments import scripted_rover, task_baselines


def test_returns_cover_the_degraded_robot_with_the_options_given():
    """On orbital navigation zero action fires no thruster, so the failure cannot change its return;
    the scripted controller's return does change, and an option reaches every env."""
    returns = task_baselines.reference_returns("OrbitalNavigation-v0", 4, 0, options={"episode_steps": 50})
    assert set(returns) == {"zero", "random", "scripted", "zero, degraded", "scripted, degraded", "aware, degraded"}
    np.testing.assert_allclose(returns["zero, degraded"], returns["zero"])
    assert not np.allclose(returns["scripted, degraded"], returns["scripted"])
    longer = task_baselines.reference_returns("OrbitalNavigation-v0", 4, 0, options={"episode_steps": 100})
    assert abs(longer["zero"]).sum() > abs(returns["zero"]).sum()


def test_scripted_rover_reports_its_speed_along_the_line(capsys):
    speeds = {}
    for lift in ([], ["--lift-seized-wheel"]):
        scripted_rover.main(["--worlds", "2", "--seconds", "8", "--drive", "1.0", "--option", "terrain='flat'",
                             "--option", "decimation=8", *lift])
        speeds[bool(lift)] = [float(s) for s in re.findall(r"speed along the line (\S+) m/s",
                                                           capsys.readouterr().out)]
    assert len(speeds[False]) == 2 and speeds[False][0] > 0.15, speeds  # nominal at full drive: about 0.22 m/s
    assert speeds[True][1] > speeds[False][1] + 0.03, speeds  # broken: the lifted wheel no longer drags


def test_the_rovers_failure_aware_reference_lifts_the_seized_wheel():
    """``aware`` on traversal is the scripted rover holding its front roll at ``LIFT_ROLL``; its
    score reaches the table."""
    rover = task_baselines.aware_policy("PlanetaryTraversal-v0").act
    roll = scripted_rover.ROLL_FRONT - scripted_rover.SUSPENSION.start
    assert isinstance(rover, scripted_rover.ScriptedRover) and rover.suspension_target[roll] == scripted_rover.LIFT_ROLL
    table = task_baselines.markdown({"PlanetaryTraversal-v0": {**dict.fromkeys(task_baselines.POLICIES, 0.5),
                                                              "aware": 0.75}}, 2)
    assert table.strip().splitlines()[-1].endswith("| 0.500 | 0.750 |")
