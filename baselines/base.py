"""Re-exports the policy interface (:mod:`crashseat_env.evaluation.policy`) and holds the ``passive`` baseline."""
from __future__ import annotations

import numpy as np

from crashseat_env.evaluation.policy import CallablePolicy, Policy, ScenarioView, decode

__all__ = ["CallablePolicy", "Policy", "ScenarioView", "decode", "Passive"]


class Passive(Policy):
    """The report's baseline: the fixed-load EA sized for 50M (14.5 g x effective weight); no control."""

    name = "passive"
    absorber = "passive"

    def act(self, obs, scenario):
        return np.zeros(obs.shape[0])
