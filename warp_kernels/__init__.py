"""Warp kernels for batched robot kinematics, IK and collision sweeps.

Imports only warp and numpy, so any Warp project can `import warp_kernels`.
"""

from ._validate import InputError
from .chain import JOINT_FIXED, JOINT_PRISMATIC, JOINT_REVOLUTE, ChainData, KinematicChain
from .fk import chain_fk, chain_jacobian, eval_fk, eval_jacobian, joint_transform

__all__ = [
    "InputError",
    "JOINT_FIXED",
    "JOINT_PRISMATIC",
    "JOINT_REVOLUTE",
    "ChainData",
    "KinematicChain",
    "chain_fk",
    "chain_jacobian",
    "eval_fk",
    "eval_jacobian",
    "joint_transform",
]
