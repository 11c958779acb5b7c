"""A toy noise model registered from outside silo-uq: independent Student-t
residuals of 4 degrees of freedom, scaled so that σ is their standard
deviation (heavier tails than the gauge's Gaussian)."""
import numpy as np
from scipy import stats

NU = 4.0
#: The t scale whose standard deviation is 1.
SCALE = np.sqrt((NU - 2) / NU)


class StudentT:
    name = "student_t"
    PARAMETERS = ()
    gaussian = False

    def check(self, curve):
        pass

    def whiten(self, z, gaps, values):
        return z, np.zeros(np.shape(z))

    def logpdf(self, e):
        return stats.t.logpdf(e, NU, scale=SCALE)

    def draws(self, rng, shape):
        return SCALE * rng.standard_t(NU, size=shape)
