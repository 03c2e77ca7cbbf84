"""Optional compiled paths of the FEM side (numba, the ``[fast]`` extra),
each beside its plain twin in `fem`, which the tests compare it with."""
