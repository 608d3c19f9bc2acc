"""Model sizes and hyper-parameters of the 2025 DreamerV3 recipe (``danijar/dreamerv3`` configs).

A size fixes the widths; :class:`DreamerConfig` holds everything else. The ``cpu`` preset is
ours, for tests and quick demos on a laptop-class CPU; its departures from the recipe are listed
beside :data:`CPU` with what each one costs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace


@dataclass(frozen=True)
class ModelSize:
    """Widths of every network (the official ``sizeXm`` blocks); ``depth`` x ``cnn_mults`` are the
    channels of the image encoder's and decoder's stages, ``kernel`` their filter size."""

    deter: int
    hidden: int
    classes: int
    units: int
    depth: int
    stoch: int = 32
    blocks: int = 8
    encoder_layers: int = 3
    decoder_layers: int = 3
    head_layers: int = 1
    actor_layers: int = 3
    critic_layers: int = 3
    bins: int = 255
    kernel: int = 5
    cnn_mults: tuple[int, ...] = (2, 3, 4, 4)


SIZES: dict[str, ModelSize] = {
    "size1m": ModelSize(deter=512, hidden=64, classes=4, units=64, depth=4),
    "size12m": ModelSize(deter=2048, hidden=256, classes=16, units=256, depth=16),
    "size25m": ModelSize(deter=3072, hidden=384, classes=24, units=384, depth=24),
    "size50m": ModelSize(deter=4096, hidden=512, classes=32, units=512, depth=32),
    "size100m": ModelSize(deter=6144, hidden=768, classes=48, units=768, depth=48),
    "size200m": ModelSize(deter=8192, hidden=1024, classes=64, units=1024, depth=64),
    "size400m": ModelSize(deter=12288, hidden=1536, classes=96, units=1536, depth=96),
    # The official ``debug`` block, widened a little so that it can still learn easy tasks (the
    # image depth of size1m, the official debug's 2 doubled).
    "debug": ModelSize(deter=64, hidden=16, classes=4, units=32, depth=4, stoch=8, blocks=4, encoder_layers=1,
                       decoder_layers=1, actor_layers=1, critic_layers=1, bins=31),
}


@dataclass(frozen=True)
class DreamerConfig:
    """Every hyper-parameter of the update other than the widths; defaults are the official ones."""

    # Loss scales.
    scale_rec: float = 1.0
    scale_rew: float = 1.0
    scale_con: float = 1.0
    scale_dyn: float = 1.0
    scale_rep: float = 0.1
    scale_policy: float = 1.0
    scale_value: float = 1.0
    scale_repval: float = 0.3
    #: Behaviour cloning of demonstrated actions (ours, not the recipe's: 0 leaves it out): the
    #: actor's negative log-likelihood of the replay's demonstrator actions, at this weight.
    scale_bc: float = 0.0
    # RSSM.
    free_nats: float = 1.0
    unimix: float = 0.01
    # Behaviour.
    imag_length: int = 15
    imag_last: int = 0  # 0: imagine from every posterior state of the batch
    horizon: int = 333
    lam: float = 0.95
    actent: float = 3e-4
    slowreg: float = 1.0
    slow_critic_rate: float = 0.02
    retnorm_rate: float = 0.01
    retnorm_limit: float = 1.0
    retnorm_low: float = 5.0
    retnorm_high: float = 95.0
    actor_min_std: float = 0.1
    actor_max_std: float = 1.0
    actor_outscale: float = 0.01
    # Optimiser.
    agc: float = 0.3
    eps: float = 1e-20
    beta1: float = 0.9
    beta2: float = 0.999
    warmup: int = 1000

    def updated(self, **changes: float) -> DreamerConfig:
        """A copy with ``changes`` applied; unknown names are an error."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown DreamerV3 hyper-parameters {unknown}; known: {sorted(known)}")
        return replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


#: The paper's recipe as constructor arguments of :class:`~sb3_dreamer.DreamerV3`; size1m is
#: what the official code uses for proprioceptive control (its ``dmc_proprio`` preset).
#:   - ``train_ratio=32`` is the paper's number, kept as stated. It is also the official default,
#:     and it is not out of line with the official proprio runs at ratio 1024: at 16 x 64 batches,
#:     the paper's 20 M steps at ratio 32 are 20e6 * 32 / 1024 = 625 K updates, the same order as
#:     ``dmc_proprio``'s 1.1 M steps at ratio 1024 (1.1 M updates). 512 worlds make data cheap, so
#:     the same compute is spread over ~18x more, more diverse data, each step replayed 32 times.
#:   - ``buffer_size=5_000_000`` is the official ``replay.size``; the paper states no replay size
#:     and runs DreamerV3 as published. At 20 M steps it holds the last quarter of the data (the
#:     constructor's 1 M default, the last 5%). Our replay lives on the training device in float32
#:     with its latents: 2.8 KB per step at size1m (45 observation and 12 action dims; 13 GiB for
#:     5 M steps) but 10.5 KB at size12m (49 GiB), so with larger sizes pass ``buffer_size``
#:     yourself or split it over GPUs (data-parallel shards hold ``buffer_size / world_size``).
PAPER: dict = dict(size="size1m", batch_size=16, batch_length=64, train_ratio=32.0, buffer_size=5_000_000)

#: For CPUs, tests and quick demos: ``DreamerV3("MlpPolicy", env, **presets.CPU)``. Each
#: departure from the recipe, with its cost:
#:   - ``debug`` widths (deter 64, 8 x 4 latents): ~40x fewer FLOPs per step than size1m; enough
#:     capacity for low-dimensional classic-control tasks, too little for the Newton tasks.
#:   - batch 8 x 32 instead of 16 x 64: 4x fewer replayed steps per update; noisier gradients.
#:   - ``imag_last=8``: imagination from the last 8 of 32 posterior states per sequence, 4x fewer
#:     imagined rollouts; the critic sees fewer start states per update.
#:   - ``learning_rate=1e-3`` and ``warmup=100``: quick runs make only a few thousand updates; at
#:     the recipe's 4e-5 the reward head alone needs thousands. Less stable on hard tasks.
#:   - ``train_ratio=256`` (one update per env step at this batch): sample-efficient, so short
#:     demos learn within a few thousand env steps; costs compute per env step.
CPU: dict = dict(size="debug", batch_size=8, batch_length=32, train_ratio=256.0, learning_rate=1e-3,
                 config={"imag_last": 8, "warmup": 100})
