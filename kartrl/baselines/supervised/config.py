"""Configuration of the supervised (NeuralKart-style) baseline: dataclasses, presets, overrides.

A :class:`SupervisedConfig` has five sections:

``env``     what the network sees (the same screens as the DRQN: grey, 72x136, frame skip 4);
``model``   the steering CNN (:class:`kartrl.baselines.steering.SteeringNet`);
``data``    the expert's noisy demonstrations that start the dataset;
``dagger``  the DAgger rounds (the model drives, the expert labels what it reaches);
``train``   the regression (Adam on the squared error of the normalised stick).

Presets: ``cpu`` (default; 1-3 minutes per track on one core) and ``tiny`` (seconds, for
tests). Overrides are ``"section.field=value"`` strings, or a bare ``"field=value"`` when the
field name is unique: the config engine of :mod:`kartrl.config.engine`, shared with the DRQN.

Example::

    cfg = build_supervised_config("cpu", ["env.track=mountain", "dagger.rounds=6"])
    assert SupervisedConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
"""

from __future__ import annotations

from dataclasses import dataclass, field

from kartrl.config.engine import SectionedConfig, check_rules, choice

__all__ = [
    "SupervisedConfig",
    "SupEnvConfig",
    "SupModelConfig",
    "SupDataConfig",
    "DaggerConfig",
    "SupTrainConfig",
    "SUPERVISED_PRESETS",
    "supervised_preset",
    "build_supervised_config",
    "apply_supervised_overrides",
]


@dataclass
class SupEnvConfig:
    """The screens the network sees (``kartrl.envs.make_env`` with ``grayscale=True``).

    Attributes:
        track: the track trained on (``farm``, ``raceway``, ``mountain`` or a track file).
        obs_height: input height in pixels.
        obs_width: input width in pixels.
        frame_skip: game frames each steering command is held for (one screen kept).
    """

    track: str = "farm"
    obs_height: int = 72
    obs_width: int = 136
    frame_skip: int = 4


@dataclass
class SupModelConfig:
    """The steering CNN: conv blocks (conv, batch norm, ReLU), then a fully connected head.

    Attributes:
        channels: output channels of each conv layer.
        kernels: kernel size of each conv layer (same length as ``channels``).
        strides: stride of each conv layer (same length as ``channels``).
        hidden: widths of the fully connected layers before the single output.
        dropout: dropout before each fully connected layer (training only).
    """

    channels: tuple[int, ...] = (16, 32, 32)
    kernels: tuple[int, ...] = (8, 4, 3)
    strides: tuple[int, ...] = (4, 2, 1)
    hidden: tuple[int, ...] = (64,)
    dropout: float = 0.2


@dataclass
class SupDataConfig:
    """The expert's demonstrations (round 0).

    The expert drives with the gas held (as the model will) and noise added to the *executed*
    stick, so the kart wanders off the centre line; the stored label is always the expert's
    own, noise-free stick for the state reached.

    Attributes:
        expert_episodes: demonstration episodes.
        noise_std: standard deviation of the steering noise, stick units (stick range +-80).
        noise_corr: AR(1) coefficient of the noise per agent step (0: white noise).
        laps: laps per collection episode (DAgger episodes too).
        max_steps: agent-step cap per collection episode (``0``: the race's own end).
        val_fraction: fraction of samples held out for the validation loss.
        val_chunk: the split is drawn per run of this many consecutive steps, so neighbouring
            (nearly identical) frames do not land on both sides.
        seed: base seed of the collection episodes' starts and noise (kept away from the race
            protocol's seeds 0..9).
    """

    expert_episodes: int = 10
    noise_std: float = 30.0
    noise_corr: float = 0.9
    laps: int = 1
    max_steps: int = 0
    val_fraction: float = 0.1
    val_chunk: int = 25
    seed: int = 10_000


@dataclass
class DaggerConfig:
    """DAgger (Ross et al. 2011): the model drives, the expert labels, aggregate, retrain.

    In round ``i`` (1-based) each executed stick is the expert's with probability
    ``beta * beta_decay ** (i - 1)`` and the model's otherwise; every visited state is labelled
    with the expert's stick.

    Attributes:
        rounds: DAgger rounds after the initial demonstration round.
        episodes: model-driven episodes per round.
        beta: probability of executing the expert's stick in round 1.
        beta_decay: factor applied to ``beta`` each further round.
        race_episodes: races run after each round's training to score it (``0``: none).
        race_seed: first seed of those races (away from the race protocol's seeds 0..9).
        select: the model kept as ``model.h5``: ``best`` (most finished races, then fastest
            mean time, then most landmarks) or ``last``.
    """

    rounds: int = 8
    episodes: int = 4
    beta: float = 0.5
    beta_decay: float = 0.5
    race_episodes: int = 3
    race_seed: int = 1000
    select: str = "best"


@dataclass
class SupTrainConfig:
    """The regression of the stick (normalised to [-1, 1]) with a squared-error loss.

    Attributes:
        epochs: passes over the dataset after round 0.
        epochs_per_round: passes over the aggregated dataset after each DAgger round (the
            network is warm-started from the previous round).
        batch_size: samples per minibatch.
        lr: Adam step size.
        weight_decay: Adam weight decay.
        seed: seed for torch and numpy.
        torch_threads: torch intra-op threads (``0``: leave torch's default).
    """

    epochs: int = 6
    epochs_per_round: int = 3
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.0
    seed: int = 0
    torch_threads: int = 1


@dataclass
class SupervisedConfig(SectionedConfig):
    """The full configuration of a supervised run; ``preset`` records where it started."""

    preset: str = "cpu"
    env: SupEnvConfig = field(default_factory=SupEnvConfig)
    model: SupModelConfig = field(default_factory=SupModelConfig)
    data: SupDataConfig = field(default_factory=SupDataConfig)
    dagger: DaggerConfig = field(default_factory=DaggerConfig)
    train: SupTrainConfig = field(default_factory=SupTrainConfig)

    PRESET_WORD = "supervised preset"

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ValueError` for inconsistent or out-of-range settings."""
        check_rules(self, (choice("dagger.select", ("best", "last")),))
        m = self.model
        if not (len(m.channels) == len(m.kernels) == len(m.strides)) or not m.channels:
            raise ValueError(
                "model.channels, model.kernels and model.strides must have the same, non-zero "
                f"length; got {m.channels}, {m.kernels}, {m.strides}"
            )
        if min(m.channels + m.kernels + m.strides) < 1 or (m.hidden and min(m.hidden) < 1):
            raise ValueError("model widths, kernels and strides must be positive")
        if not 0.0 <= m.dropout < 1.0:
            raise ValueError(f"model.dropout={m.dropout} must be in [0, 1)")
        if self.env.obs_height < 16 or self.env.obs_width < 16 or self.env.frame_skip < 1:
            raise ValueError("env.obs_height/obs_width must be >= 16 and env.frame_skip >= 1")
        d, g, t = self.data, self.dagger, self.train
        if d.expert_episodes < 1 or d.laps < 1 or d.max_steps < 0 or d.val_chunk < 1:
            raise ValueError("data.expert_episodes, laps, val_chunk >= 1 and max_steps >= 0")
        if not 0.0 <= d.val_fraction < 1.0:
            raise ValueError(f"data.val_fraction={d.val_fraction} must be in [0, 1)")
        if g.rounds < 0 or g.episodes < 1 or g.race_episodes < 0:
            raise ValueError("dagger.rounds >= 0, dagger.episodes >= 1, race_episodes >= 0")
        if not (0.0 <= g.beta <= 1.0 and 0.0 <= g.beta_decay <= 1.0):
            raise ValueError("dagger.beta and dagger.beta_decay must be in [0, 1]")
        if t.epochs < 1 or t.epochs_per_round < 1 or t.batch_size < 1 or t.lr <= 0:
            raise ValueError("train.epochs, epochs_per_round, batch_size >= 1 and lr > 0")

    @property
    def obs_shape(self) -> tuple[int, int]:
        """``(H, W)`` of the network input."""
        return (self.env.obs_height, self.env.obs_width)

    def beta_at(self, round_index: int) -> float:
        """The expert-mixing probability of DAgger round ``round_index`` (1-based)."""
        return self.dagger.beta * self.dagger.beta_decay ** (round_index - 1)


def _cpu() -> SupervisedConfig:
    return SupervisedConfig(preset="cpu")


def _tiny() -> SupervisedConfig:
    return SupervisedConfig(
        preset="tiny",
        env=SupEnvConfig(obs_height=36, obs_width=36),
        model=SupModelConfig(channels=(4, 8, 8), hidden=(8,), dropout=0.0),
        data=SupDataConfig(expert_episodes=2, max_steps=30, val_chunk=5, val_fraction=0.2),
        dagger=DaggerConfig(rounds=2, episodes=1, race_episodes=1),
        train=SupTrainConfig(epochs=1, epochs_per_round=1, batch_size=16),
    )


SUPERVISED_PRESETS = {"cpu": _cpu, "tiny": _tiny}
SupervisedConfig.PRESETS = SUPERVISED_PRESETS


def supervised_preset(name: str) -> SupervisedConfig:
    """A fresh copy of the named preset; unknown names raise :class:`ValueError`."""
    return SupervisedConfig.from_preset(name)


def build_supervised_config(
    preset_name: str = "cpu", overrides: list[str] | tuple[str, ...] = ()
) -> SupervisedConfig:
    """The named preset with ``"key=value"`` overrides applied (what the CLI calls)."""
    return SupervisedConfig.build(preset_name, overrides)


def apply_supervised_overrides(
    cfg: SupervisedConfig, overrides: list[str] | tuple[str, ...]
) -> SupervisedConfig:
    """A copy of ``cfg`` with ``"section.field=value"`` (or unique ``"field=value"``) applied."""
    return cfg.with_overrides(overrides)
