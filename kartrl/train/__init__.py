"""Training: schedules, the learner, the actor, the loop, and a policy for racing."""

from kartrl.train.actor import Actor, StepResult
from kartrl.train.learner import Learner, UpdateResult
from kartrl.train.loop import TrainResult, train
from kartrl.train.policy import RecurrentPolicy, epsilon_greedy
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
    "epsilon_greedy",
    "epsilon_schedule",
    "train",
]
