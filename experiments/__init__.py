"""The experiments behind the results pages: the paper's reproduction (``reproduce_paper``), pre-training
and adaptation as the protocols run them (``pretraining``, ``adaptation``), the protocols and the
examples' task settings (``protocol``, ``tasks``, ``toy``), the tasks' scripted controllers and reference
scores (``scripted_*``, ``task_baselines``), the PPO baseline, diagnostics (``diagnose_*``) and
benchmarks (``benchmark*``, ``env_benchmark``). Each script runs as ``python -m experiments.<name>``;
the user-facing scripts in ``examples/`` call these modules' functions."""
