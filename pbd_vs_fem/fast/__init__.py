"""Optional fast paths that both engines and the outputs may use, each
beside its plain reference twin, which the tests compare it with."""
