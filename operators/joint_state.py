"""What the operators that take a ``JointState`` share: its values rearranged from the order of its ``name`` list
into the robot's joint order.

A ``JointState`` may name its joints in any order (as ROS allows); an operator that controls or simulates a robot
computes once, from the names, the robot's index of each entry (``order``) and rearranges every sample's
positions, velocities and efforts with :func:`in_joint_order`.
"""

from __future__ import annotations

import numpy as np


def in_joint_order(values, order: list[int]) -> np.ndarray | None:
    """``values`` whose k-th entry belongs to joint ``order[k]``, rearranged into joint order (None stays None).

    Parameters
    ----------
    values
        One value per joint, in the order of a ``JointState``'s ``name`` list; or None (a field not given).
    order
        For each entry of ``values``, the index of its joint in the robot's joint order: a permutation of
        ``range(len(values))``.

    Examples
    --------
    A robot's joints are ``a1, a2, a3``; a JointState names them ``a3, a1, a2``:

    >>> joints = ["a1", "a2", "a3"]
    >>> order = [joints.index(name) for name in ["a3", "a1", "a2"]]
    >>> in_joint_order([0.3, 0.1, 0.2], order).tolist()
    [0.1, 0.2, 0.3]
    >>> in_joint_order(None, order) is None
    True
    """
    if values is None:
        return None
    result = np.empty(len(values))
    result[order] = values
    return result
