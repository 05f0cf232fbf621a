"""The scan simulator: synthetic towers with known answers, and realistic scans of them, the
oracle of the tests and the demo.

:mod:`analysis.simulate.synthetic` builds a tower from its specification (exact planes,
segments, per-wall perturbations), samples it simply, and computes the truth by the spec's
definitions with the reference formulas (:mod:`analysis.reference`). The realistic scans put
the tower in a scene (:mod:`analysis.simulate.scene`: ground, ledges, roof, neighbours,
vegetation, damage, unseen parts) and scan it with a sensor (:mod:`analysis.simulate.sensors`:
TLS stations or UAV lines); :mod:`analysis.simulate.scenarios` runs them and names the test
scenes.
"""

from analysis.simulate.scenarios import hidden_walls, scenarios, simulate
from analysis.simulate.scene import Hidden, Neighbour, Scene
from analysis.simulate.sensors import ALS, TLS

__all__ = ["ALS", "Hidden", "Neighbour", "Scene", "TLS", "hidden_walls", "scenarios", "simulate"]
