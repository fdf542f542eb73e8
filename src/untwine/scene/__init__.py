"""One simulated scene for a person to look at: ``untwine sim`` and ``untwine view``.

An application over the simulated cell, the policies and the episode loop:
build and settle a bin, save its depth and colour pictures, run one FGE
attempt through :func:`untwine.episode.run_attempts` (with a video), or open
MuJoCo's viewer on it.
"""
