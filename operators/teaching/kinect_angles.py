"""Arm joint angles from Kinect skeleton points by the space-vector method.

The method, its eqs. 1-3 and its Fig. 4 are those of Li, Zhong, Yang, Yang, "An Incremental Learning Framework
to Enhance Teaching by Demonstration Based on Multimodal Sensor Fusion" (Front. Neurorobot. 2020).

Plain numpy, no runtime; every function broadcasts over leading axes (arrays of shape (..., 3)).
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES = ("shoulder_pitch", "shoulder_yaw", "shoulder_roll", "elbow_pitch", "elbow_roll")
SKELETON_POINTS = ("torso", "neck", "shoulder", "elbow", "wrist", "hand")
"""The skeleton points the method needs, in the order of :func:`space_vector_angles`'s arguments."""

_TINY = 1e-12


def vector_angle(first, second, name: str = "angle") -> np.ndarray:
    """Angle (rad, in [0, pi]) between two vectors by the law of cosines, eq. 2:
    ``cos = first . second / (|first| |second|)``; the vector norms are eq. 1's distances.
    ValueError naming ``name`` when either vector has zero length.

    >>> round(float(np.degrees(vector_angle([1, 0, 0], [1, 1, 0]))), 6)
    45.0
    """
    first, second = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    lengths = np.linalg.norm(first, axis=-1) * np.linalg.norm(second, axis=-1)
    if np.any(lengths < _TINY):
        raise ValueError(f"{name} is undefined: one of its two vectors has zero length")
    return np.arccos(np.clip(np.sum(first * second, axis=-1) / lengths, -1.0, 1.0))


def space_vector_angles(torso, neck, shoulder, elbow, wrist, hand, up_axis: int = 1) -> np.ndarray:
    """The five arm angles ``[shoulder_pitch, shoulder_yaw, shoulder_roll, elbow_pitch, elbow_roll]`` (rad, each in
    [0, pi]) from six skeleton points in the camera frame (m), by the space-vector approach of Li et al.,
    "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on Multimodal Sensor Fusion".

    With the letters of the paper's Fig. 4, A = ``torso``, B = ``neck``, O = ``shoulder``, C = ``elbow``,
    D = ``wrist``, E = ``hand``:

    - shoulder pitch, angle AOC: between OA and OC (eq. 2); 0 with the arm hanging along the trunk.
    - shoulder yaw, angle JAK: between AJ and AK, the projections of OB and OC on the horizontal XZ plane
      (the plane normal to ``up_axis``; Kinect's Y is up). 0 would be the upper arm pointing at the neck.
    - shoulder roll, angle MON: between the normals OM = OB x OC of plane BOC and CH = CO x CD of plane OCD
      (eq. 3, CH translated to O).
    - elbow pitch, angle OCD: by eq. 2 between the segment vectors OC and CD, so 0 is a straight arm (the
      paper's joint-1/joint-2 form of eq. 2, and the zero initial pose its Myo angles assume).
    - elbow roll, angle HCL: between the normals CH of plane OCD and DL = DC x DE of plane CDE.

    The paper names B only in its missing figure. B is taken as the neck (Kinect's SpineShoulder): plane BOC
    must hold the shoulder line, and the projection of OB must not vanish, which rules out the torso point.
    Angles are unsigned, as eq. 2 gives them; the yaw is undefined for a vertical upper arm and the rolls for a
    straight elbow or wrist (ValueError names the angle when a vector is exactly zero).

    Kinect frame (Y up), a left arm reaching towards the camera (-Z), forearm raised, hand bent 30 degrees
    out of the arm plane (so the plane normals of the elbow roll make 150 degrees):

    >>> angles = space_vector_angles(
    ...     torso=[0.2, -0.3, 0], neck=[0.2, 0, 0], shoulder=[0, 0, 0],
    ...     elbow=[0, 0, -0.3], wrist=[0, 0.27, -0.3], hand=[-0.04, 0.27, -0.369282])
    >>> np.round(np.degrees(angles), 3).tolist()
    [90.0, 90.0, 90.0, 90.0, 150.0]
    """
    torso, neck, shoulder, elbow, wrist, hand = (
        np.asarray(p, dtype=float) for p in (torso, neck, shoulder, elbow, wrist, hand)
    )
    oa, ob, oc = torso - shoulder, neck - shoulder, elbow - shoulder
    co, cd = -oc, wrist - elbow
    dc, de = -cd, hand - wrist
    horizontal = np.ones(3)
    horizontal[up_axis] = 0.0
    om, ch, dl = np.cross(ob, oc), np.cross(co, cd), np.cross(dc, de)
    return np.stack(
        [
            vector_angle(oa, oc, "shoulder_pitch"),
            vector_angle(ob * horizontal, oc * horizontal, "shoulder_yaw"),
            vector_angle(om, ch, "shoulder_roll"),
            vector_angle(oc, cd, "elbow_pitch"),
            vector_angle(ch, dl, "elbow_roll"),
        ],
        axis=-1,
    )
