"""untwine: robotic bin picking of entangled objects.

The package follows one loop, each subpackage sitting on one arrow of it::

    observe (depth, force) -> perceive (grasps, maps) -> decide (policy)
        -> act (motion primitive) -> measure (outcome)

``untwine.vision`` (perceive) imports nothing else of untwine except
``untwine.errors`` so that it runs on a robot PC without MuJoCo.
"""

__version__ = "0.1.0"
