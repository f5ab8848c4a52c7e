"""The DRQN's presets, and building a config from one with overrides.

Four presets exist:

``paper``
    The numbers of Chen et al. (320x240 grey input, the 32-64-128-256 conv stack, LSTM of 900,
    minibatch 40, sequences of 8 with a burn-in of 4, 10 000-frame replay, reward-proportional
    priority, gamma 0.9, RMSProp, epsilon 1.0 -> 0.1, target copy every N episodes). Meant for a
    GPU: one update pushes 40 x 8 frames of 240x320 through the network.
``fast`` (default)
    The recipe of one command on two CPU cores (``docs/training.md``, "The fast preset"; on
    farm its driver stays to the end of the run, on raceway and mountain to the run's model,
    the mean of its last four checkpoints or its best where the mean falls short): the
    ``cpu`` preset's network and departures at a 36x68 input (the convs still tile the frame
    and end in the same 1x2 map, left and right apart), 8 envs stepped together with a replay
    ratio of 2, the finish learnt as terminal, 800k env steps with the step size held at
    2.5e-4 to 400k and then falling to 5e-5. On the simulator's raceway and mountain it trains
    longer, with gamma 0.97, the step size falling to 1e-5 and the mean of the last four
    checkpoints as the run's model, a cost for each frame off the road and advantage learning
    (alpha 0.9, widening the gaps between its actions' Q values); on mountain also with
    sequences of 16, 5-step returns, the last four frames as conv1's input, 20 evaluation races
    a checkpoint and a replay of 300k frames (:data:`TRACK_SETTINGS`, applied under any
    ``--set``).
``cpu``
    The first CPU recipe, the default until the ``fast`` preset. Same kernels, strides, heads
    and sequence scheme, but 72x136 grey input, narrower channels (16-32-32-64) and an LSTM of
    128, so that env, actor and learner run on two cores. 72x136 is
    chosen so that the stride-4 convs and the pools tile the whole frame (at 60x80 conv2 would
    never see the bottom 40% of the image, at 72x96 the right quarter) and the final 1x2 map
    keeps left and right apart; see :mod:`kartrl.model`. Minibatch 16 x 8 and one update per 8
    env steps (``benchmarks/learner_throughput.py`` measures what that costs). It also departs
    from the paper where that was needed to learn within the budget (``docs/training.md``): no
    batch norm, 3-step double-DQN targets, epsilon decaying over 100k steps, 400k steps in all,
    the ``plain`` head (``--set model.head=paper`` for the paper's two streams), rewards clipped
    to 1, the finish line bootstrapped past, and a greedy evaluation at every checkpoint.
``tiny``
    A few-second configuration for tests.
"""

from __future__ import annotations

from kartrl.config.drqn import (
    Config,
    EnvConfig,
    ExploreConfig,
    LearnerConfig,
    ModelConfig,
    ReplayConfig,
    RunConfig,
)

__all__ = [
    "DEFAULT_PRESET",
    "PRESETS",
    "TRACK_SETTINGS",
    "apply_overrides",
    "build_config",
    "default_preset",
    "preset",
]


def _paper() -> Config:
    return Config(
        preset="paper",
        env=EnvConfig(obs_height=240, obs_width=320),
        model=ModelConfig(channels=(32, 64, 128, 256), lstm_hidden=900, head="paper"),
        replay=ReplayConfig(capacity=10_000, seq_len=8, burn_in=4, priority="reward"),
        learner=LearnerConfig(
            learning_starts=5_000,
            train_every=4,
            batch_size=40,
            gamma=0.9,
            optimizer="rmsprop",
            lr=2.5e-4,
            target_update_every=10,
            target_update_unit="episodes",
        ),
        explore=ExploreConfig(eps_decay_steps=500_000),
        run=RunConfig(total_steps=2_000_000),
    )


def _cpu() -> Config:
    # The recipe of the shipped models (models/README.md, docs/training.md): departures from the
    # paper that made the DRQN learn on two cores. No batch norm (its train/eval statistics
    # disagree between learner, target and actor), 3-step double-DQN targets, a faster epsilon
    # decay, and the plain head, which learnt fastest of the heads tried. Rewards clipped to 1
    # and the finish bootstrapped past: every lap then pays the same for the same picture, so the
    # start/finish line no longer looks like a 100-point cliff on laps 1 and 2.
    return Config(
        preset="cpu",
        env=EnvConfig(finish_is_terminal=False, reward_clip=1.0),
        model=ModelConfig(batch_norm=False, head="plain"),
        learner=LearnerConfig(n_step=3, double_dqn=True),
        explore=ExploreConfig(eps_decay_steps=100_000),
        run=RunConfig(total_steps=400_000, checkpoint_every=25_000, eval_episodes=5),
    )


def _fast() -> Config:
    # The default (docs/training.md, "The fast preset"): the cpu preset's network at half its
    # input (36x68, where a driver came three to four times sooner than at 72x136), 8 envs
    # stepped together at a replay ratio of 2, the finish learnt as terminal, and a step size
    # held at 2.5e-4 until 400k and then falling to 5e-5 at 800k. On farm the driver it finds
    # stayed to the end of the run in 3 seeds of 3. Raceway and mountain: TRACK_SETTINGS.
    cfg = _cpu()
    cfg.preset = "fast"
    cfg.env.obs_height, cfg.env.obs_width = 36, 68
    cfg.env.finish_is_terminal = True
    cfg.learner.replay_ratio = 2.0
    cfg.learner.lr_decay_start, cfg.learner.lr_decay_steps = 400_000, 400_000
    cfg.learner.lr_end = 5e-5
    cfg.run.num_envs = 8
    cfg.run.total_steps = 800_000
    cfg.run.checkpoint_every = 100_000
    cfg.validate()
    return cfg


def _tiny() -> Config:
    return Config(
        preset="tiny",
        env=EnvConfig(obs_height=36, obs_width=36, max_episode_steps=50),
        model=ModelConfig(channels=(4, 8, 8, 8), lstm_hidden=16),
        replay=ReplayConfig(capacity=400, seq_len=6, burn_in=2),
        learner=LearnerConfig(
            learning_starts=50,
            train_every=4,
            batch_size=4,
            target_update_every=20,
            target_update_unit="updates",
        ),
        explore=ExploreConfig(eps_decay_steps=200),
        run=RunConfig(total_steps=300, checkpoint_every=0, device="cpu"),
    )


PRESETS = {"paper": _paper, "cpu": _cpu, "fast": _fast, "tiny": _tiny}
Config.PRESETS = PRESETS

TRACK_SETTINGS = {
    "fast": {
        # Raceway's driver comes later than farm's: 800k with farm's schedule found none in
        # seed 0 (13 landmarks of 120 from 200k on). At gamma 0.9, 1.6M found one in every
        # seed, and none held to the final checkpoint: its races ended at the one hairpin,
        # where the expert brakes from 22 to 12 m/s. Gamma 0.97 (a horizon of about 4.4 s
        # instead of 1.3 s) held the driver to the final checkpoint in 3 seeds of 3. With the
        # step size falling to 1e-5 (not 5e-5) the final was within 5 % of the run's best in 5
        # seeds of 6, against 2 of 3 (docs/training.md, "Raceway: mountain's end does not ...").
        # Three fresh seeds then held in none of 3: finals 0, 8 and 1 of 10, seed 6 without a
        # driver in 1.6M (docs/training.md, "Raceway on fresh seeds 6-8"). Their drivers left
        # the road at the hairpin and their failed races ended off it; a cost of 0.02 a frame
        # off the road found a driver in all three by 403k and held it: finals 9, 10 and 10 of
        # 10, each within 5 % of its run's best (docs/training.md, "Raceway: a cost for ...").
        # On fresh seeds 9-11 its finals held in 1 of 3 (5, 10 and 6 of 10); the loop's end
        # rule (the mean of the last four unless its evaluation finishes fewer races than the
        # best checkpoint's) ended every run on a model that finished 10 of 10, each within
        # 5 % of its run's best (docs/training.md, "Raceway: the end rule on fresh seeds ...").
        # That rule has since given way to the mean as one more checkpoint, the run's model
        # where it ranks first (docs/training.md, "The run's model: whichever ranks first ...").
        # Advantage learning (alpha 0.9: each target less 0.9 times the target network's gap
        # from the best action to the one taken): on fresh seeds 36-38 the run's models held in
        # 3 of 3 (10/10 each, median 117.64 s against the default's 120.15 s) and the last eight
        # checkpoints finished 225 of 240 races against the best default triple's 208, by a rule
        # committed before the runs (docs/plans/advantage-raceway.md; docs/training.md,
        # "Raceway: advantage learning, fresh seeds 36-38, kept").
        "raceway": (
            "learner.gamma=0.97",
            "run.total_steps=1600000",
            "learner.lr_decay_start=1200000",
            "learner.lr_decay_steps=400000",
            "learner.lr_end=1e-5",
            "env.kwargs=offroad_cost=0.02",
            "run.end_average=4",
            "learner.advantage=0.9",
        ),
        # Mountain's bends need braking well before them: gamma 0.9 (a horizon of about 1.3 s)
        # found no driver there by 800k in any seed; gamma 0.97 finished training races in
        # every seed by 1.6M. Trained to 4M, with sequences of 16 and 5-step returns the last
        # eight checkpoints of 3 seeds finished 75 % of their races; with the preset's 8 and 3,
        # 25 %. Nothing on the screen shows the kart's speed: with conv1 seeing the last four
        # frames (frame_stack 4) the last eight finished 86 % and 14 of 24 held (9 or 10 of
        # 10), against 7 of 24 with one frame; the finals 9, 9 and 7 of 10, against 6, 5 and 5.
        # The finals still flipped: with the step size falling to 1e-5 (not 5e-5) and the mean
        # of the last four checkpoints as the run's model, it finished 9 or 10 of 10 in 6 seeds
        # of 6 (docs/training.md, "Mountain: a step size falling to 1e-5, and the mean ...").
        # The run's model is picked by 20 evaluation races per checkpoint, not 5: replayed on
        # 12 mountain runs, 10-race picks held in 11 where 5-race picks held in 9; on 15, the
        # 20-race picks held in 13 as the 10-race picks did, finishing 144 races of 150 to 142
        # (docs/training.md, "The run's model: whichever ranks first ...").
        # A replay of 300k frames (not 30k): on fresh seeds 24-26 the run's models held in 3
        # of 3 (10, 9 and 10 of 10, median 135.36 s) and the last eight checkpoints finished
        # 199 of 240 races, by a rule written before the runs (docs/training.md, "Mountain: a
        # replay of 300k frames on fresh seeds 24-26, kept"). It costs RAM (about 1.2 GB a run)
        # and a 430 MB replay snapshot at each checkpoint.
        # A cost for each frame off the road, as raceway's: on fresh seeds 27-29, on top of the
        # 300k replay, the run's models held in 3 of 3 (9, 10 and 10 of 10, median 130.64 s)
        # and the last eight checkpoints finished 234 of 240 races, every one holding, by a
        # rule committed before the runs (docs/plans/both-mountain.md; docs/training.md,
        # "Mountain: the off-road cost on the 300k default, fresh seeds 27-29, kept").
        # Advantage learning, as raceway's (alpha 0.9): on fresh seeds 30-32 the run's models held
        # in 3 of 3 (10/10 each, median 119.59 s against 130.64 s) and the last eight checkpoints
        # finished 240 of 240 races against 234, by a rule committed before the runs
        # (docs/plans/advantage-mountain.md; docs/training.md, "Mountain: advantage learning,
        # fresh seeds 30-32, kept").
        "mountain": (
            "learner.gamma=0.97",
            "replay.seq_len=16",
            "learner.n_step=5",
            "model.frame_stack=4",
            "run.total_steps=4000000",
            "learner.lr_decay_start=1600000",
            "learner.lr_decay_steps=800000",
            "learner.lr_end=1e-5",
            "run.end_average=4",
            "run.eval_episodes=20",
            "replay.capacity=300000",
            "env.kwargs=offroad_cost=0.02",
            "learner.advantage=0.9",
        ),
    },
}
"""Per preset, per track of the built-in simulator: overrides that go in before the user's."""
Config.TRACK_SETTINGS = TRACK_SETTINGS

DEFAULT_PRESET = "fast"
"""What ``kartrl train`` and ``kartrl sweep`` use on the built-in simulator when no ``--preset``
is given."""


def default_preset(env_kind: str = "kart") -> str:
    """The preset of a run given none: ``fast`` on the built-in simulator, where it was measured;
    ``cpu`` on every other env kind, whose one env at a time it was measured with (Mario Kart 64
    through gym-mupen64plus runs one emulator per host: its controller port is fixed)."""
    return DEFAULT_PRESET if env_kind == "kart" else "cpu"


def preset(name: str) -> Config:
    """A fresh copy of the named preset; unknown names raise :class:`ValueError`."""
    return Config.from_preset(name)


def build_config(
    preset_name: str = DEFAULT_PRESET, overrides: list[str] | tuple[str, ...] = ()
) -> Config:
    """The named preset with ``"key=value"`` overrides applied (what the CLI calls)."""
    return Config.build(preset_name, overrides)


def apply_overrides(cfg: Config, overrides: list[str] | tuple[str, ...]) -> Config:
    """A copy of ``cfg`` with ``"section.field=value"`` (or unique ``"field=value"``) applied."""
    return cfg.with_overrides(overrides)
