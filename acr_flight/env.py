"""The public home of the environment (docs/interfaces.md): ``VectorEnv`` and ``parallel_env``,
implemented in ``acr_flight.model.env``."""

from acr_flight.model.env import AcrParallelEnv, VectorEnv, parallel_env

__all__ = ["AcrParallelEnv", "VectorEnv", "parallel_env"]
