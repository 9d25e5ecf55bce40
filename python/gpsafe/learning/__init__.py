"""Learning the model uncertainty: GP regression backed by the C++ core.

* ``GaussianProcess`` — exact SE-ARD GP, a scikit-learn regressor with O(N^2) ``add``/``remove``.
* ``CompoundGP`` — the compound kernel of thesis Chapter 6 for control-affine residuals, with
  the joint posterior of the drift and gain parts.
* ``AffineDotProductGP`` — the affine-dot-product kernel of ref. [38] (tied hyperparameters).
"""

from gpsafe.learning.compound import AffineDotProductGP, CompoundGP, PartsPosterior
from gpsafe.learning.gp import GaussianProcess, NotPositiveDefiniteError

__all__ = [
    "AffineDotProductGP",
    "CompoundGP",
    "GaussianProcess",
    "NotPositiveDefiniteError",
    "PartsPosterior",
]
