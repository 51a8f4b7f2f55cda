"""Warp kernels for batched robot kinematics, IK and collision sweeps.

Imports only warp and numpy, so any Warp project can `import warp_kernels`.
"""

from ._launch import cpu_thread_count
from ._validate import InputError
from .chain import JOINT_FIXED, JOINT_PRISMATIC, JOINT_REVOLUTE, ChainData, KinematicChain
from .fk import chain_fk, chain_jacobian, eval_fk, eval_jacobian, joint_transform
from .ik import IKConfig, IKPathResult, IKResult, IKSeedMode, IKSelect, eval_conditioning, solve_ik, solve_ik_path
from .narrow import DEFAULT_NARROW_TOL, LinkHulls
from .sdf import BoxEnvironment, MeshEnvironment, ObjectGeometry, box_sdf, env_distance, env_object_distance, eval_sdf
from .sweep import (
    HIT_NONE,
    HIT_OBJECT_ENV,
    HIT_ROBOT_ENV,
    HIT_ROBOT_OBJECT,
    HIT_SELF,
    OBJECT_FIXED,
    OBJECT_HELD,
    OBJECT_NONE,
    SphereModel,
    SweepResult,
    check_collisions,
    sweep_collisions,
)

__all__ = [
    "DEFAULT_NARROW_TOL",
    "LinkHulls",
    "HIT_NONE",
    "HIT_OBJECT_ENV",
    "HIT_ROBOT_ENV",
    "HIT_ROBOT_OBJECT",
    "HIT_SELF",
    "OBJECT_FIXED",
    "OBJECT_HELD",
    "OBJECT_NONE",
    "BoxEnvironment",
    "MeshEnvironment",
    "ObjectGeometry",
    "SphereModel",
    "SweepResult",
    "box_sdf",
    "check_collisions",
    "cpu_thread_count",
    "env_distance",
    "env_object_distance",
    "eval_conditioning",
    "eval_sdf",
    "sweep_collisions",
    "InputError",
    "JOINT_FIXED",
    "JOINT_PRISMATIC",
    "JOINT_REVOLUTE",
    "ChainData",
    "IKConfig",
    "IKPathResult",
    "IKResult",
    "IKSeedMode",
    "IKSelect",
    "KinematicChain",
    "chain_fk",
    "chain_jacobian",
    "eval_fk",
    "eval_jacobian",
    "joint_transform",
    "solve_ik",
    "solve_ik_path",
]
