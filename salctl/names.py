"""The names that a run configuration's string fields take, in one place with no imports, so
that planning checks them without reaching up to the modules that implement them."""

from __future__ import annotations

EVAL_GOALS = ("cycle", "random")
"""Values of ``train.eval_goals``."""
COLLECTORS = ("inline", "parallel", "decoupled")
"""Values of ``train.collector`` (`salctl.envs.collector`, `salctl.decoupled`)."""
EVALUATORS = ("inline", "parallel")
"""Values of ``train.evaluator`` (`salctl.evaluation`)."""
AFFINITY_SPACES = ("action", "parameters")
"""Values of ``train.affinity_space`` (`salctl.affinity`)."""
INFER_METHODS = ("transfer", "latent", "affinity")
"""Values of ``train.infer_method`` and ``salctl alignment infer --method``
(`salctl.infer.methods`)."""
