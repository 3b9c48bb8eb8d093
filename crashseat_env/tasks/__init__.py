"""What an agent is asked to do, as values: the crash and ride-and-crash tasks (observation, reward,
termination, summary), the scenario sampler, the environments' typed config and the task registry."""
