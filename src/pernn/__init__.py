"""pernn: physics-encoded residual neural networks, reproduced and fixed, as a DVC pipeline."""

from pernn.numerics import pin_environment as _pin

__version__ = "0.1.0"

_pin()  # the same CPU code paths on every machine, before numpy or torch loads (pernn.numerics)
