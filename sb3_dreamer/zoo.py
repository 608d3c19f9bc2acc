"""RL Baselines3 Zoo support without forking it (``pip install "sb3-dreamer[zoo]"``).

    python -m sb3_dreamer.zoo train --algo dreamerv3 --env Pendulum-v1 --num-threads 1
    python -m sb3_dreamer.zoo enjoy --algo dreamerv3 --env Pendulum-v1 --no-render -n 1000
    python -m sb3_dreamer.zoo train --algo dreamerv3 --env newton_tasks/OrbitalNavigation-v0

The entry point adds ``dreamerv3`` to ``rl_zoo3``'s algorithm table, points ``--conf-file`` at the
packaged hyper-parameters (:data:`HYPERPARAMS`) unless one is given, imports ``newton_tasks`` for
its env ids, and hands over to ``rl_zoo3``'s own ``train`` or ``enjoy`` script, so every Zoo option
keeps its meaning (the Zoo's plot scripts need no algorithm table: run them from ``rl_zoo3``).
What does not fit DreamerV3 fails before any work starts: learning-rate
schedules (the recipe has its own warm-up) and Optuna search (no sampler for DreamerV3 yet).
"""

from __future__ import annotations

import importlib
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

from sb3_dreamer.dreamer import DreamerV3

#: The name of the algorithm in the Zoo (``--algo dreamerv3``).
ALGO = "dreamerv3"
#: Tuned entries for Pendulum-v1, CartPole-v1 and the three Newton tasks.
HYPERPARAMS = pathlib.Path(__file__).resolve().parent / "hyperparams" / f"{ALGO}.yml"
#: What ``rl_zoo3.enjoy`` passes every algorithm as ``custom_objects`` (for the Zoo's own
#: algorithms); a DreamerV3 keeps its saved, constant learning rate instead.
ENJOY_OBJECTS = ("learning_rate", "lr_schedule", "clip_range")
#: Hyper-parameters that fix the shapes of a saved model: continuing a trained agent (``-i``) checks them.
SHAPE_PARAMETERS = ("size", "config")
#: The Zoo scripts that need the algorithm table (its plot scripts do not: run them from ``rl_zoo3``).
SCRIPTS = ("train", "enjoy")


def constant_learning_rate(value: Any) -> Any:
    """The value of the Zoo's ``ConstantSchedule``; any other schedule is refused."""
    from stable_baselines3.common.utils import ConstantSchedule

    if isinstance(value, ConstantSchedule):
        return value.val
    if callable(value):
        raise TypeError(f"learning_rate={value!r}: DreamerV3 takes a constant learning rate (its warm-up is "
                        "config['warmup']); write a number, not 'lin_...', in the hyper-parameter file")
    return value


class ZooDreamerV3(DreamerV3):
    """:class:`DreamerV3` as the Zoo builds, loads and resumes it; it saves plain DreamerV3 files.

    The Zoo wraps a numeric ``learning_rate`` in a ``ConstantSchedule``, passes ``enjoy`` the
    ``custom_objects`` of its other algorithms, passes every hyper-parameter to ``load`` when
    continuing a trained agent (``-i``), and ``truncate_last_traj`` to ``load_replay_buffer``;
    this class maps each onto DreamerV3's API.
    """

    def __init__(self, policy: Any, env: Any, learning_rate: Any = 4e-5, **kwargs: Any) -> None:
        super().__init__(policy, env, learning_rate=constant_learning_rate(learning_rate), **kwargs)

    @classmethod
    def load(cls, path: Any, env: Any = None, device: Any = "auto", custom_objects: dict[str, Any] | None = None,
             print_system_info: bool = False, force_reset: bool = True, **kwargs: Any) -> DreamerV3:
        """``DreamerV3.load``; hyper-parameters that fix the saved shapes must match the saved ones."""
        custom_objects = {k: v for k, v in (custom_objects or {}).items() if k not in ENJOY_OBJECTS} or None
        if "learning_rate" in kwargs:
            kwargs["learning_rate"] = constant_learning_rate(kwargs["learning_rate"])
        expected = {k: kwargs.pop(k) for k in SHAPE_PARAMETERS if k in kwargs}
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        if "size" in expected and expected["size"] != model.size:
            raise ValueError(f"the trained agent {path} has size {model.size!r}, the hyper-parameters say "
                             f"{expected['size']!r}")
        if "config" in expected:
            from sb3_dreamer.validation import make_config

            if make_config(expected["config"]) != model.dreamer_config:
                raise ValueError(f"the trained agent {path} was built with config {model.dreamer_config}, the "
                                 f"hyper-parameters say {expected['config']}")
        return model

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True, check_counters: bool = True) -> None:
        """``DreamerV3.load_replay_buffer``; ``truncate_last_traj`` only concerns HER replays and is ignored."""
        super().load_replay_buffer(path, check_counters=check_counters)


def no_sampler(*args: Any) -> dict[str, Any]:
    """Stands in for an Optuna sampler, so that ``--optimize`` fails with a clear message."""
    raise NotImplementedError("--optimize-hyperparameters is not supported for dreamerv3 yet (there is no "
                              "Optuna sampler for it); tune with --hyperparams or your own Optuna loop")


def register() -> None:
    """Add ``dreamerv3`` to ``rl_zoo3``'s algorithm and sampler tables (idempotent)."""
    try:
        from rl_zoo3 import ALGOS
        from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER
    except ImportError as error:
        raise ImportError('the RL Zoo entry point needs rl_zoo3: pip install "sb3-dreamer[zoo]"') from error
    ALGOS[ALGO] = ZooDreamerV3
    HYPERPARAMS_SAMPLER[ALGO] = no_sampler


def _has_option(argv: Sequence[str], *names: str) -> bool:
    return any(arg in names or arg.split("=")[0] in names for arg in argv)


def _algo(argv: Sequence[str]) -> str | None:
    for i, arg in enumerate(argv):
        if arg == "--algo" and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith("--algo="):
            return arg.split("=", 1)[1]
    return None


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m sb3_dreamer.zoo SCRIPT [Zoo options]`` with SCRIPT one of :data:`SCRIPTS`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in SCRIPTS:
        raise SystemExit(f"usage: python -m sb3_dreamer.zoo {{{','.join(SCRIPTS)}}} [rl_zoo3 options]; got "
                         f"{argv[:1] or 'nothing'}")
    script, options = argv[0], argv[1:]
    register()
    if _algo(options) == ALGO and script == "train" and not _has_option(options, "-conf", "--conf-file"):
        options += ["--conf-file", str(HYPERPARAMS)]
    if any("newton_tasks/" in arg for arg in options):
        import newton_tasks  # noqa: F401  (registers the newton_tasks/<TaskId> Gymnasium ids)

    run = importlib.import_module(f"rl_zoo3.{script}")
    saved = sys.argv
    sys.argv = [f"sb3_dreamer.zoo {script}", *options]  # the Zoo's scripts parse sys.argv
    try:
        getattr(run, script)()
    finally:
        sys.argv = saved


if __name__ == "__main__":
    main()
