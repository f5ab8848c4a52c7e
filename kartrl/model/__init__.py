"""The deep recurrent Q-network of Chen et al.

* :mod:`~kartrl.model.network` — the conv trunk, the LSTM and :class:`DRQN` (architecture,
  shapes and batch-norm notes);
* :mod:`~kartrl.model.heads` — the Q heads (``paper``, ``plain``, ``dueling``) behind one
  :class:`Head` interface, and the :data:`HEADS` registry they are built from (how to add one).
"""

from kartrl.model.heads import HEADS, DuelingHead, Head, PaperHead, PlainHead
from kartrl.model.network import (
    DRQN,
    KERNELS,
    PADDINGS,
    STRIDES,
    ConvBlock,
    LayerShape,
    LSTMState,
    build_model,
    conv_shapes,
)

__all__ = [
    "DRQN", "HEADS", "KERNELS", "PADDINGS", "STRIDES",
    "ConvBlock", "DuelingHead", "Head", "LayerShape", "LSTMState", "PaperHead", "PlainHead",
    "build_model", "conv_shapes",
]  # fmt: skip
