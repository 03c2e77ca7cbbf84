"""Measures of one compared state: fields at the follower sites, errors,
ν_gauge, the ν fit, the energy scale, the lag curve, the rule's continuum
limit and stencil, and the one door into both engines (`engines`)."""
