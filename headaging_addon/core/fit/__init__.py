"""Landmarks found automatically on a head of any topology by fitting the hm08 template.

Steps (one module each): :mod:`.target` checks and prepares the head; :mod:`.align` finds the
rigid + scale pose from the head's own axes and size (or from seed points); :mod:`.prior`
shapes the template by a few MakeHuman deformation modes fitted with the pose; :mod:`.nicp`
deforms the template onto it (optimal-step non-rigid ICP, Amberg et al. 2007, with a
stiffness schedule); :mod:`.pipeline` carries the 38 hm08 landmarks over, snaps them to the
surface and measures how certain each one is. Entry point: :func:`fit_landmarks`.
"""

from .pipeline import FitError, FitResult, fit_landmarks, units

__all__ = ["FitError", "FitResult", "fit_landmarks", "units"]
