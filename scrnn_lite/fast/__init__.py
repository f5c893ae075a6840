"""The fast model: SC-RNN with the same parameters and the same function as the reference
(:mod:`scrnn_lite.scrnn`), computed with fused, hoisted and hand-differentiated steps
(:mod:`.model`, :mod:`.spatial`, :mod:`.walk`) and, for a few sequences at prediction, a
walk in C (:mod:`.native`, ``csrc/``). Training, evaluation and the benchmark use it;
the notebooks and the tests read the reference. It imports the reference model's modules
(config, attention, cells, scrnn, predictor) and nothing of training or evaluation."""

from .model import FastSCRNN

__all__ = ["FastSCRNN"]
