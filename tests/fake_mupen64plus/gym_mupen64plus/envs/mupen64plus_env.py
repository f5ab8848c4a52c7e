"""The fake Mupen64PlusEnv: the real class's step order and attributes, no emulator."""

import json
import os

import gym
from gym import spaces

SCR_W, SCR_H, SCR_D = 640, 480, 3


def _read_config():
    path = os.path.join(os.path.dirname(__file__), "config.yml")
    config = {}
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if ":" in line:
                key, value = (s.strip() for s in line.split(":", 1))
                config[key] = int(value) if value.isdigit() else value
    return config


class ControllerServer:
    """Stands in for ControllerHTTPServer: holds frame_skip, records every poll's controls."""

    def __init__(self, frame_skip):
        self.frame_skip = frame_skip
        self.polls = []

    def send_controls(self, controls, poll):
        # the input-bot plugin gets the controller state as JSON: numpy values fail here
        payload = json.dumps(controls)
        for _ in range(max(1, self.frame_skip)):
            self.polls.append(json.loads(payload))
            poll(controls)


class Mupen64PlusEnv(gym.Env):
    metadata = {"render.modes": ["human", "rgb_array"]}

    def __init__(self):
        self.config = _read_config()
        self.reset_count = 0
        self.step_count = 0
        self.episode_over = False
        self.numpy_array = None
        self.controller_server = ControllerServer(int(self.config.get("FRAME_SKIP", 5)))
        self.observation_space = spaces.Box(low=0, high=255, shape=(SCR_H, SCR_W, SCR_D))
        self.sent_actions = []  # every action _step received, as given (for tests)

    def _step(self, action):
        self._act(action)
        obs = self._observe()
        self.episode_over = self._evaluate_end_state()
        reward = self._get_reward()
        self.step_count += 1
        return obs, reward, self.episode_over, {}

    def _act(self, controls):
        assert isinstance(controls, list) and len(controls) == 16, controls
        self.controller_server.send_controls(controls, self._poll)

    def _reset(self):
        self.reset_count += 1
        self.step_count = 0
        return self._observe()

    def _render(self, mode="human", close=False):
        return self.numpy_array if mode == "rgb_array" else None

    def _close(self):
        self.closed = True
