"""Robot models: one MJCF file per robot, read by Pinocchio for kinematics and control and by MuJoCo for simulation.

Both libraries read the same file, so a controller and the simulated arm it drives can never disagree about
link lengths, joint axes or masses. Every file in this folder declares the sites ``shoulder``, ``elbow``,
``wrist`` and ``ee``, a keyframe ``home``, joint position limits, and the joint velocity limits in a
``<custom><numeric name="velocity_limit">`` (rad/s, joint order), because Pinocchio reads MJCF velocity
limits as infinite and MuJoCo has no field for them.

Pinocchio 4.1's MJCF reader has traps that a new file must avoid (tests/test_robots.py catches each one by
comparing the two libraries over random configurations): it leaves masses at zero unless every body has an
explicit ``<inertial>``; it reads only the first body tree under ``<worldbody>`` and drops the placement of a
jointless root body (so such a root must sit at the world origin); and it misplaces a site that is two or more
jointless bodies below the last joint (put the site one level up, with the offset added).

>>> robot = load("kuka_lwr4")
>>> robot.joint_names
('a1', 'a2', 'a3', 'a4', 'a5', 'a6', 'a7')
>>> pose = robot.site_pose(np.zeros(7), "ee")
>>> pose.translation.round(4).tolist()  # upright: 0.3105 + 0.40 + 0.39 + 0.078
[0.0, 0.0, 1.1785]
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import mujoco
import numpy as np
import pinocchio as pin

ROBOT_DIR = Path(__file__).resolve().parent
SITES = ("shoulder", "elbow", "wrist", "ee")


def names() -> list[str]:
    """The robots that :func:`load` knows: the MJCF files in this folder."""
    return sorted(path.stem for path in ROBOT_DIR.glob("*.xml"))


RobotName = Literal[tuple(names())]
"""A robot name as a pydantic parameter type: validation lists the known robots."""


def mjcf_files() -> dict[str, Path]:
    """Robot name -> MJCF file: the catalog flowcore's Rerun view finds through entry-point group flowcore.robots."""
    return {name: ROBOT_DIR / f"{name}.xml" for name in names()}


def load(name: str) -> "Robot":
    """Load robot ``name`` (one of :func:`names`); raise ValueError listing the known names otherwise."""
    path = ROBOT_DIR / f"{name}.xml"
    if not path.is_file():
        raise ValueError(f"unknown robot {name!r}; known robots: {', '.join(names())}")
    return Robot(path)


class Robot:
    """A robot arm read from its MJCF file: Pinocchio model and data, joint names and limits.

    The kinematic and dynamic quantities below are those of Pinocchio. Jacobians are 6 x nv, linear rows
    first, expressed in the world frame at the site (Pinocchio's LOCAL_WORLD_ALIGNED, MuJoCo's mj_jacSite).
    """

    def __init__(self, mjcf_path: Path):
        self.name = mjcf_path.stem
        self.mjcf_path = mjcf_path
        self.model = pin.buildModelFromMJCF(str(mjcf_path))
        self.data = self.model.createData()
        self.joint_names = tuple(self.model.names[1:])
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.effort_limit = self.model.effortLimit.copy()
        self.velocity_limit = _velocity_limits(mjcf_path, self.model.nv)
        self.site_ids = {site: self._frame_id(site) for site in SITES}
        if "home" not in self.model.referenceConfigurations:
            raise ValueError(f"{mjcf_path}: no <keyframe><key name=\"home\" qpos=...>; every robot needs one")
        self.home = self.model.referenceConfigurations["home"].copy()

    def _frame_id(self, site: str) -> int:
        if not self.model.existFrame(site):
            raise ValueError(f"{self.mjcf_path}: no <site name=\"{site}\">; every robot needs the sites {SITES}")
        return self.model.getFrameId(site)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, {self.model.nq} joints)"

    @property
    def nq(self) -> int:
        return self.model.nq

    def _configuration(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ValueError(
                f"{self.name}: expected {self.model.nq} joint positions {self.joint_names}, got shape {q.shape}"
            )
        return q

    def site_pose(self, q, site: str = "ee") -> pin.SE3:
        """World pose of ``site`` at configuration ``q`` (translation in m, rotation matrix)."""
        pin.forwardKinematics(self.model, self.data, self._configuration(q))
        return pin.updateFramePlacement(self.model, self.data, self.site_ids[site]).copy()

    def site_poses(self, q) -> dict[str, pin.SE3]:
        """World poses of all :data:`SITES` at ``q``, from one forward-kinematics pass."""
        pin.forwardKinematics(self.model, self.data, self._configuration(q))
        return {
            site: pin.updateFramePlacement(self.model, self.data, frame).copy() for site, frame in self.site_ids.items()
        }

    def site_jacobian(self, q, site: str = "ee") -> np.ndarray:
        """6 x nv Jacobian of ``site`` (linear rows first), LOCAL_WORLD_ALIGNED."""
        return pin.computeFrameJacobian(
            self.model, self.data, self._configuration(q), self.site_ids[site], pin.LOCAL_WORLD_ALIGNED
        )

    def site_pose_and_jacobian(self, q, site: str = "ee") -> tuple[pin.SE3, np.ndarray]:
        """:meth:`site_pose` and :meth:`site_jacobian` from one forward-kinematics pass (what a controller needs)."""
        frame = self.site_ids[site]
        jacobian = pin.computeFrameJacobian(
            self.model, self.data, self._configuration(q), frame, pin.LOCAL_WORLD_ALIGNED
        )
        return pin.updateFramePlacement(self.model, self.data, frame).copy(), jacobian

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia matrix at ``q``, rotor armature included (symmetric, nv x nv)."""
        upper = np.triu(pin.crba(self.model, self.data, self._configuration(q)))
        return upper + np.triu(upper, 1).T

    def gravity(self, q) -> np.ndarray:
        """Joint torques that hold the arm still against gravity at ``q`` (N m)."""
        return pin.computeGeneralizedGravity(self.model, self.data, self._configuration(q)).copy()


def _velocity_limits(mjcf_path: Path, joint_count: int) -> np.ndarray:
    model = mujoco.MjModel.from_xml_path(str(mjcf_path))
    numeric_names = [model.numeric(index).name for index in range(model.nnumeric)]
    if "velocity_limit" not in numeric_names:
        raise ValueError(
            f"{mjcf_path}: no <custom><numeric name=\"velocity_limit\" data=...> with {joint_count} values (rad/s)"
        )
    limits = model.numeric("velocity_limit").data.copy()
    if limits.shape != (joint_count,) or not np.all(limits > 0):
        raise ValueError(
            f"{mjcf_path}: numeric velocity_limit must hold {joint_count} positive values (rad/s), "
            f"got {limits.tolist()}"
        )
    return limits
