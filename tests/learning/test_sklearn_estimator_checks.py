"""scikit-learn's own estimator checks on GaussianProcess (none skipped)."""

from sklearn.utils.estimator_checks import parametrize_with_checks

from gpsafe.learning import GaussianProcess


@parametrize_with_checks([GaussianProcess(), GaussianProcess(length_scale=[1.0], optimize=False)])
def test_sklearn_compatible(estimator, check):
    check(estimator)
