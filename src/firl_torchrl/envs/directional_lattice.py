"""Deprecated: moved to :mod:`firl_torchrl.exact.directional_lattice` (this path is removed in the next release)."""

from firl_torchrl._deprecated import moved_module

__getattr__ = moved_module(__name__, "firl_torchrl.exact.directional_lattice")
