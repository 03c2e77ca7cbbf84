"""Lattice PBD against finite-element elasticity on the same shapes and motions."""

__version__ = "0.1.0"
