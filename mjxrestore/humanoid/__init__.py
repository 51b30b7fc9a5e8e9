"""The simulated SMPL humanoid: skeleton constants, MJCF generation, SMPL model files."""

from mjxrestore.humanoid.mjcf import (HumanoidConfig, HumanoidIndex, build_mjcf, build_model,
                                      humanoid_index, put_model, rest_qpos)
from mjxrestore.humanoid.skeleton import JOINT_NAMES, PARENTS, Skeleton

__all__ = ["HumanoidConfig", "HumanoidIndex", "JOINT_NAMES", "PARENTS", "Skeleton", "build_mjcf",
           "build_model", "humanoid_index", "put_model", "rest_qpos"]
