"""``constant-ideal``: the scenario-aware constant MREA command that just uses the whole stroke."""
from __future__ import annotations

from crashseat_env.physics.rollout import full_stroke_constant_force

from .base import Policy, ScenarioView


class ConstantIdeal(Policy):
    """Soft landing: per scenario, the smallest constant command (bisection, 40 halvings of 0-15 kN)
    whose stroke stays within 381 mm; 15 kN where none does (then it hits the end-stop)."""

    name = "constant-ideal"
    uses_scenario = True

    def __init__(self, iterations: int = 40):
        self.iterations = iterations
        self.force_N = None
        self.feasible = None

    def reset(self, scenario: ScenarioView) -> None:
        self.force_N, _, self.feasible = full_stroke_constant_force(scenario.params, "mrea",
                                                                    iterations=self.iterations, dt=scenario.dt)

    def act(self, obs, scenario):
        return self.force_N
