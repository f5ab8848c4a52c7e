"""Drivers that are not learned by RL: the expert (pure pursuit) and scripted references."""

from kartrl.baselines.expert import ExpertDriver
from kartrl.baselines.scripted import RandomDriver, StraightDriver

__all__ = ["ExpertDriver", "RandomDriver", "StraightDriver"]
