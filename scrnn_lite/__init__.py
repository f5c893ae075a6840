"""scrnn_lite: SC-RNN (Skeleton-joint Co-attention RNN), its ablations, the baselines of
its tables, the losses, training and evaluation, and the ``scrnn`` command."""

__version__ = "0.1.0"
