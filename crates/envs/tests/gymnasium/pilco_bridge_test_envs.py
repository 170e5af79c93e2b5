"""Gymnasium environments for the bridge tests of `envs`: they crash, hang,
raise or misreport on request."""

import os
import sys
import time

import gymnasium as gym
import numpy as np


class Scripted(gym.Env):
    """Observes the step count; rewards the action."""

    def __init__(self, crash_at=0, hang_at=0, bad_obs_at=0, raise_at=0):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.crash_at, self.hang_at = crash_at, hang_at
        self.bad_obs_at, self.raise_at = bad_obs_at, raise_at
        self.t = 0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1), {}

    def step(self, action):
        self.t += 1
        if self.t == self.crash_at:
            print("pilco test env: crashing on purpose", file=sys.stderr, flush=True)
            os._exit(7)
        if self.t == self.hang_at:
            time.sleep(600)
        if self.t == self.raise_at:
            raise ValueError("pilco test env: raising on purpose")
        obs = np.full(2 if self.t == self.bad_obs_at else 1, float(self.t))
        # Printing must not disturb the protocol.
        print("pilco test env: step", self.t)
        return obs, float(action[0]), False, self.t >= 5, {}


class NeedsMissing(gym.Env):
    def __init__(self):
        import pilco_no_such_module  # noqa: F401


class DiscreteActions(gym.Env):
    def __init__(self):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float64)
        self.action_space = gym.spaces.Discrete(3)


gym.register("PilcoScripted-v0", entry_point=Scripted, disable_env_checker=True)
gym.register("PilcoNeedsMissing-v0", entry_point=NeedsMissing, disable_env_checker=True)
gym.register("PilcoDiscrete-v0", entry_point=DiscreteActions, disable_env_checker=True)
