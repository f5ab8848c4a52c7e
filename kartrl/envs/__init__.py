"""Environments: the built-in kart simulator (``sim``, built by :mod:`kartrl.envs.kart`), the
adapters of the other env kinds (:mod:`kartrl.envs.registry`), action sets and wrappers.

:func:`kartrl.envs.factory.make_env_factory` builds the env every command uses (training,
evaluation, racing, pictures) from a config, so their preprocessing can never differ. This
package imports nothing heavy: ``import kartrl`` stays light.
"""

TRACKS = ("farm", "raceway", "mountain")
"""The built-in simulator's tracks (after Moo Moo Farm, Luigi Raceway, Choco Mountain)."""
