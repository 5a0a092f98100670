"""The learners ``agent.name`` accepts: each is a step mechanism over the one DQN update.

Names only, and no imports: the bottom of the agents package, which the
configuration (``agents.config`` validates ``agent.name`` against it) and the agent
registry (``agents.registry``) read without loading the training code.
``agents.collect`` maps every name to its collector and checks, when it is
imported, that it has one for each. A new learner adds its name here and its
collector there.
"""

from __future__ import annotations

#: The built-in learners, in the order ``--help`` lists them.
LEARNERS: tuple[str, ...] = ("dqn", "nstep", "elastic")
