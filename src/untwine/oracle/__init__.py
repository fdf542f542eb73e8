"""The algorithmic supervisor's geometry (thesis 3.4): decide from the full state.

Pure geometry on part skeletons (world polylines); no simulator, no torch:

* :mod:`untwine.oracle.crossings`: project skeletons along a view direction,
  find crossings between parts, annotate +1 (above) / -1 (below), fig. 3.4;
* :mod:`untwine.oracle.supervisor`: RecogTangle rules (a)-(d) and pull
  planning over 48 view directions, fig. 3.5;
* :mod:`untwine.oracle.grasps`: grasps across a part's rod from its skeleton.

The policies that act on it (``oracle``, ``oracle_pull``, ``oracle_pdp``) are
in :mod:`untwine.policies.oracle`; data collection with them is the
application :mod:`untwine.collect`.
"""
