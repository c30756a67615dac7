"""The radar scene-flow network, every loss it trains with and the kNN they share, one home.

- :mod:`radarflow.model`: the network (architecture only: no I/O, optimiser or training code);
  the edge imports it for inference and federated local training.
- :mod:`radarflow.losses`: the training objective (paper Eqs. 6-9) and RaFlow's self-supervised
  L_self, which needs nothing but two radar frames, so a vehicle can fine-tune on its own
  recordings with the very loss the trainer uses.
- :mod:`radarflow.neighbours`: the kNN helpers of the model's layers and of L_self.

Pure computation on tensors: this package imports no service and no fleet plumbing.
"""
