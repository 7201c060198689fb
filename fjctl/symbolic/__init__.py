"""Symbolic derivations (SymPy): rigid-arm dynamics, the flexible-joint model,
its singular-perturbation decomposition, the EKF Jacobians and code generation.

Importing this subpackage imports SymPy; the numeric runtime never does.
"""

from .builtins import (
    BUILTIN_ARMS,
    PAPER_GRAVITY,
    paper_link_lengths,
    paper_two_link_payload_symbolic,
    paper_two_link_symbolic,
)
from .codegen import CODEGEN_VERSION, generate_module_source, inputs_hash, write_module
from .flexible import FlexibleJointModel, flexible_joint_model
from .mechanics import (
    SymbolicArm,
    christoffel_coriolis,
    custom_arm,
    gravity_from_potential,
    planar_arm_symbolic,
    potential_from_gravity,
)
from .perturbation import (
    elastic_rhs,
    fast_subsystem_rhs,
    slow_manifold,
    slow_subsystem_acceleration,
)

__all__ = [
    "BUILTIN_ARMS",
    "CODEGEN_VERSION",
    "PAPER_GRAVITY",
    "FlexibleJointModel",
    "SymbolicArm",
    "christoffel_coriolis",
    "custom_arm",
    "elastic_rhs",
    "fast_subsystem_rhs",
    "flexible_joint_model",
    "generate_module_source",
    "gravity_from_potential",
    "inputs_hash",
    "paper_link_lengths",
    "paper_two_link_payload_symbolic",
    "paper_two_link_symbolic",
    "planar_arm_symbolic",
    "potential_from_gravity",
    "slow_manifold",
    "slow_subsystem_acceleration",
    "write_module",
]
