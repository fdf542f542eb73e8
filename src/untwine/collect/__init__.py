"""Data collection: the supervisor works simulated bins and labels what it did (thesis 3.4).

An application over the episode loop and the supervisor, as ravens' demos are
over its environments and oracles:

* :mod:`untwine.collect.label`: one attempt -> PickNet / PullNet samples;
* :mod:`untwine.collect.episode`: one episode (the loop with the labelling
  hooks) -> one shard;
* :mod:`untwine.collect.dataset`: the dataset folder: plan, manifest, resume,
  verification, pictures of samples;
* :mod:`untwine.collect.commands`: ``untwine collect`` and ``untwine data``.

The arrays of a shard are defined in :mod:`untwine.learn.samples`.
"""
