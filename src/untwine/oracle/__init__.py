"""The algorithmic supervisor (thesis 3.4): decide with the simulator's full state.

* :mod:`untwine.oracle.crossings`: project skeletons along a view direction,
  find crossings between parts, annotate +1 (above) / -1 (below), fig. 3.4;
* :mod:`untwine.oracle.supervisor`: RecogTangle rules (a)-(d) and pull
  planning over 48 view directions, fig. 3.5;
* :mod:`untwine.oracle.policy`: the ``oracle`` and ``oracle_pull`` policies
  (FGE grasp restricted to the target part's pixels);
* :mod:`untwine.oracle.collect` / :mod:`untwine.oracle.dataset`: Algorithm 1
  data collection into sharded npz datasets with a manifest, resumable;
* :mod:`untwine.oracle.commands`: ``untwine collect`` and ``untwine data``.

Only ``collect`` imports MuJoCo (lazily); the geometry runs anywhere.
"""
