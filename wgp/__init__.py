"""wgp: grasp-dependent placement feasibility for a Franka Panda moving a cuboid between pedestals."""

from .errors import WgpError

__version__ = "0.1.0"
__all__ = ["WgpError", "__version__"]
