"""Optional fast paths that both engines and the outputs may use (the
``[fast]`` extra, or a second process). Each module here has a plain twin
(scipy, pyamg, scikit-fem, drawing in process) that its callers fall back
to where it does not load, and that the tests compare it with."""
