"""untwine: robotic bin picking of entangled objects.

The package follows one loop, each subpackage sitting on one arrow of it::

    observe (depth, force) -> perceive (grasps, maps) -> decide (policy)
        -> act (motion primitive) -> measure (outcome)

``untwine.vision`` (perceive) imports nothing else of untwine except
``untwine.errors`` so that it runs on a robot PC without MuJoCo.
"""

import os

# numpy's OpenBLAS starts a thread per core for every matrix product, and the threads
# spin between products: untwine's products are small (N x 3 points times a rotation),
# where that costs many times the CPU of one thread (a (65536, 3) @ (3, 3) product: 28x
# the CPU on a busy 2-core machine; in a one-worker collection, DepthFrame.to_world took
# 17.5 of 49 s CPU). One thread unless the environment says otherwise; it applies when
# untwine is imported before numpy (the ``untwine`` command, worker processes).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
