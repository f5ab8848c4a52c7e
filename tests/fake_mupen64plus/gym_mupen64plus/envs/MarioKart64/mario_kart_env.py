"""The fake MarioKartEnv: the real action padding, reward rules and end rules."""

from gym import spaces

from gym_mupen64plus.envs.MarioKart64 import hud
from gym_mupen64plus.envs.mupen64plus_env import Mupen64PlusEnv

LAPS = 3


class MarioKartEnv(Mupen64PlusEnv):
    DEFAULT_STEP_REWARD = -0.1
    LAP_REWARD = 100
    CHECKPOINT_REWARD = 0.5
    BACKWARDS_PUNISHMENT = -1
    END_REWARD = 1000
    ENABLE_CHECKPOINTS = False

    def __init__(self, character="mario", course="LuigiRaceway"):
        super().__init__()
        self.course = course
        self.position = 0  # checkpoints along the race: the whole fake game state
        self.lap = 1
        self.last_ckpt = -1
        self.action_space = spaces.MultiDiscrete([[-80, 80], [-80, 80], [0, 1], [0, 1], [0, 1]])

    def _step(self, action):
        self.sent_actions.append(action)
        controls = action + [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]  # as the real env: lists only
        return super()._step(controls)

    def _poll(self, controls):
        x, _, a, b = controls[:4]
        if a and not b:
            self.position += 2 if abs(x) <= 40 else 1
        elif b:
            self.position = max(0, self.position - 1)
        self.position = min(self.position, LAPS * hud.PER_LAP)

    def _observe(self):
        self.numpy_array = hud.draw_frame(self.position, LAPS, self._race_done())
        return self.numpy_array

    def _race_done(self):
        return self.position >= LAPS * hud.PER_LAP

    def _evaluate_end_state(self):
        return self._race_done()

    def _get_reward(self):
        lap = min(LAPS, self.position // hud.PER_LAP + 1)
        ckpt = self.position - (lap - 1) * hud.PER_LAP - 1
        reward = self.DEFAULT_STEP_REWARD
        if self.episode_over:
            reward = 5 * (1250 - self.step_count) + self.END_REWARD
        elif lap > self.lap:
            reward = self.LAP_REWARD
        elif self.ENABLE_CHECKPOINTS and ckpt > self.last_ckpt:
            reward = self.CHECKPOINT_REWARD
        elif self.ENABLE_CHECKPOINTS and ckpt < self.last_ckpt:
            reward = self.BACKWARDS_PUNISHMENT
        self.lap, self.last_ckpt = lap, ckpt
        return reward

    def _reset(self):
        # after a race: "Course Change" and the same course again; mid-race: pause, "Retry"
        self.position, self.lap, self.last_ckpt = 0, 1, -1
        self.episode_over = False
        return super()._reset()
