"""The supervised baseline: a NeuralKart-style CNN that imitates the expert, trained with DAgger.

==================================  ====================================================
:mod:`~kartrl.baselines.supervised.config`   its sectioned config and presets
:mod:`~kartrl.baselines.supervised.env`      the screens it sees and the controls it drives
:mod:`~kartrl.baselines.supervised.collect`  expert demonstrations and DAgger data
:mod:`~kartrl.baselines.supervised.fit`      the regression
:mod:`~kartrl.baselines.supervised.files`    datasets, the run table and model files (HDF5)
:mod:`~kartrl.baselines.supervised.dagger`   the DAgger loop, :func:`train_supervised`
==================================  ====================================================

Its race agent is :class:`kartrl.evaluate.agents.SupervisedAgent`, beside the other agents. This
package imports none of its modules itself: the DAgger loop races through
:mod:`kartrl.evaluate`, which reads the model files here, so each module is imported by name.
"""
