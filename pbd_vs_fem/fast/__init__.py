"""Optional compiled paths that both engines may use (the ``[fast]``
extra). Each module here has a plain twin in scipy / pyamg / scikit-fem
that its callers fall back to where it does not load, and that the tests
compare it with."""
