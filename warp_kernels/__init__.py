"""Warp kernels for batched robot kinematics, IK and collision sweeps.

Imports only warp and numpy, so any Warp project can `import warp_kernels`.
"""

from ._validate import InputError
from .chain import JOINT_FIXED, JOINT_PRISMATIC, JOINT_REVOLUTE, ChainData, KinematicChain
from .fk import chain_fk, chain_jacobian, eval_fk, eval_jacobian, joint_transform
from .ik import IKConfig, IKPathResult, IKResult, IKSeedMode, solve_ik, solve_ik_path

__all__ = [
    "InputError",
    "JOINT_FIXED",
    "JOINT_PRISMATIC",
    "JOINT_REVOLUTE",
    "ChainData",
    "IKConfig",
    "IKPathResult",
    "IKResult",
    "IKSeedMode",
    "KinematicChain",
    "chain_fk",
    "chain_jacobian",
    "eval_fk",
    "eval_jacobian",
    "joint_transform",
    "solve_ik",
    "solve_ik_path",
]
