"""gym 0.7.4 spaces: Box has no dtype (float bounds), MultiDiscrete takes [[min, max], ...]."""

import numpy as np


class Box:
    def __init__(self, low, high, shape=None):
        if shape is None:
            self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        else:
            self.low, self.high = np.full(shape, low, float), np.full(shape, high, float)
        self.shape = self.low.shape


class Discrete:
    def __init__(self, n):
        self.n = n


class MultiDiscrete:
    def __init__(self, array_of_param_array):
        self.low = np.array([x[0] for x in array_of_param_array])
        self.high = np.array([x[1] for x in array_of_param_array])
        self.num_discrete_space = self.low.shape[0]
