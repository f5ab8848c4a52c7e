"""Evaluation and racing: the race protocol (:mod:`~kartrl.evaluate.protocol`), the agents that
race (:mod:`~kartrl.evaluate.agents`), ``kartrl eval`` (:mod:`~kartrl.evaluate.evaluation`) and
race videos (:mod:`~kartrl.evaluate.video`)."""
