"""pernn: physics-encoded residual neural networks, reproduced and fixed, as a DVC pipeline."""

__version__ = "0.1.0"
