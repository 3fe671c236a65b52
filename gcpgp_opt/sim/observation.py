"""Agent observations of the simulation: log replay (non-reactive) and IDM agents (reactive).

Every observation reports the scenario's tracks, in the scenario's order, one sample at a time
(:class:`~gcpgp_opt.types.AgentTracks` with T = 1); a track absent at an iteration has ``valid = False``.
Lifecycle: :meth:`AbstractObservation.reset` before iteration 0, :meth:`AbstractObservation.observe` at
iteration i, :meth:`AbstractObservation.update` to advance from iteration i to i + 1 (given the ego state
at i, as nuPlan's ``update_observation`` sees the history buffer before the new ego state is appended).
"""

from __future__ import annotations

import abc

from gcpgp_opt.scenarios.scenario import Scenario
from gcpgp_opt.sim.idm import IDMParameters
from gcpgp_opt.types import AgentTracks, EgoStates


class AbstractObservation(abc.ABC):
    """Source of the agents the planner sees."""

    @abc.abstractmethod
    def reset(self) -> None:
        """Prepare iteration 0."""

    @abc.abstractmethod
    def observe(self, iteration: int) -> AgentTracks:
        """(N, 1) tracks at ``iteration``."""

    @abc.abstractmethod
    def update(self, iteration: int, ego_state: EgoStates) -> None:
        """Advance from ``iteration`` to ``iteration + 1``; ``ego_state`` (1,) is the ego at ``iteration``."""


class LogReplayObservation(AbstractObservation):
    """nuPlan's ``TracksObservation``: every object exactly as logged."""

    def __init__(self, scenario: Scenario) -> None:
        self._scenario = scenario

    def reset(self) -> None:
        """Nothing to reset (stateless)."""

    def observe(self, iteration: int) -> AgentTracks:
        sc = self._scenario
        if not 0 <= iteration < sc.num_iterations:
            raise ValueError(f"iteration {iteration} outside the scenario (0..{sc.num_iterations - 1})")
        return sc.agents.at(sc.index_of_iteration(iteration))

    def update(self, iteration: int, ego_state: EgoStates) -> None:
        """Log replay ignores the ego."""


class IDMAgentsObservation(AbstractObservation):
    """nuPlan's ``IDMAgents`` (reactive): vehicles present at iteration 0 follow lanes with IDM."""

    def __init__(
        self,
        scenario: Scenario,
        params: IDMParameters | None = None,
    ) -> None:
        self._scenario = scenario
        self.params = (
            params
            if params is not None
            else IDMParameters(
                target_velocity=10.0, min_gap=1.0, headway=1.5, accel_max=1.0, decel_max=2.0, exponent=4.0
            )
        )

    def reset(self) -> None:
        raise NotImplementedError("IDM agents are being implemented")

    def observe(self, iteration: int) -> AgentTracks:
        raise NotImplementedError("IDM agents are being implemented")

    def update(self, iteration: int, ego_state: EgoStates) -> None:
        raise NotImplementedError("IDM agents are being implemented")


__all__ = ["AbstractObservation", "IDMAgentsObservation", "LogReplayObservation"]
