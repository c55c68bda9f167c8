"""Statistics and wording for reports, computed from the run they describe.

Small modules, one concept each:

- :mod:`~apaa_jax.analysis.intervals`: a mean with an interval that stays inside what is
  possible (Student-t from 5 samples on, the min-max range below), as named fields;
- :mod:`~apaa_jax.analysis.windows`: the windows a report averages over, and their labels;
- :mod:`~apaa_jax.analysis.ratios`: a share of a reference value, only where it means something;
- :mod:`~apaa_jax.analysis.convergence`: the stated definition of "episodes to converge";
- :mod:`~apaa_jax.analysis.salvages`: which AUVs salvaged which target in a trajectory.
"""
