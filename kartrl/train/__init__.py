"""Training: schedules, the learner, the actor, the loop, and a policy for racing."""

from kartrl.train.actor import Actor, StepResult
from kartrl.train.learner import Learner, UpdateResult, resolve_device
from kartrl.train.loop import TrainResult, make_env_factory, train
from kartrl.train.policy import RecurrentPolicy, load_policy
from kartrl.train.schedules import LinearSchedule, beta_schedule, epsilon_schedule

__all__ = [
    "Actor",
    "Learner",
    "LinearSchedule",
    "RecurrentPolicy",
    "StepResult",
    "TrainResult",
    "UpdateResult",
    "beta_schedule",
    "epsilon_schedule",
    "load_policy",
    "make_env_factory",
    "resolve_device",
    "train",
]
