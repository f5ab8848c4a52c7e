"""The fake discrete MK64 env: Discrete(12), the real ACTION_MAP, checkpoint rewards on."""

from gym import spaces

from gym_mupen64plus.envs.MarioKart64.mario_kart_env import MarioKartEnv

ACTION_MAP = [
    ("NO_OP", [0, 0, 0, 0, 0]),
    ("STRAIGHT", [0, 0, 1, 0, 0]),
    ("BRAKE", [0, 0, 0, 1, 0]),
    ("BACK_UP", [0, -80, 0, 1, 0]),
    ("SOFT_LEFT", [-20, 0, 1, 0, 0]),
    ("LEFT", [-40, 0, 1, 0, 0]),
    ("HARD_LEFT", [-60, 0, 1, 0, 0]),
    ("EXTREME_LEFT", [-80, 0, 1, 0, 0]),
    ("SOFT_RIGHT", [20, 0, 1, 0, 0]),
    ("RIGHT", [40, 0, 1, 0, 0]),
    ("HARD_RIGHT", [60, 0, 1, 0, 0]),
    ("EXTREME_RIGHT", [80, 0, 1, 0, 0]),
]


class MarioKartDiscreteEnv(MarioKartEnv):
    ENABLE_CHECKPOINTS = True

    def __init__(self, character="mario", course="LuigiRaceway"):
        super().__init__(character=character, course=course)
        self.action_space = spaces.Discrete(len(ACTION_MAP))

    def _step(self, action):
        self.sent_actions.append(action)
        controls = list(ACTION_MAP[action][1]) + [0] * 11
        return super(MarioKartEnv, self)._step(controls)
