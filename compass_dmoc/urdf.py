"""URDF of the compass biped, generated from :class:`CompassParameters`.

The checked-in ``urdf/compass_gait.urdf`` is :func:`compass_urdf` at the default
parameters (a test holds the two equal), so masses and lengths are changed by
parameters, never by editing XML.

Kinematic tree (fixed base): ``stance_foot`` (at the origin) --stance_ankle--> ``stance_leg``
(point mass m at mid-leg, hip mass M at its top) --hip--> ``swing_leg`` (point mass m at
mid-leg) --fixed--> ``swing_foot``. Both revolute joints turn about -y, so a positive
angle is counter-clockwise in the x-z plane seen with +x to the right and +z up.
With ``floating_base=True`` the stance foot rides on prismatic x and z joints (the model
used for the plastic impact, where the foot is free until the impulse acts).
"""

from __future__ import annotations

from pathlib import Path

from .parameters import CompassParameters

#: Rotational inertia given to each point mass [kg m^2]: valid (positive definite) for
#: Pinocchio, negligible for the dynamics (a test bounds its effect on M(q) by 1e-9).
POINT_MASS_INERTIA: float = 1e-12

#: Where the default URDF is checked in.
DEFAULT_URDF_PATH: Path = Path(__file__).resolve().parent.parent / "urdf" / "compass_gait.urdf"


def _inertial(mass: float, z: float) -> str:
    i = POINT_MASS_INERTIA
    return (
        f'    <inertial>\n      <origin xyz="0 0 {z:.17g}" rpy="0 0 0"/>\n'
        f'      <mass value="{mass:.17g}"/>\n'
        f'      <inertia ixx="{i:.17g}" ixy="0" ixz="0" iyy="{i:.17g}" iyz="0" izz="{i:.17g}"/>\n'
        "    </inertial>\n"
    )


def _revolute(name: str, parent: str, child: str, z: float) -> str:
    return (
        f'  <joint name="{name}" type="revolute">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="0 0 {z:.17g}" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>\n'
        '    <limit lower="-6.283185307179586" upper="6.283185307179586"'
        ' effort="1000" velocity="100"/>\n'
        "  </joint>\n"
    )


def _prismatic(name: str, parent: str, child: str, axis: str) -> str:
    return (
        f'  <joint name="{name}" type="prismatic">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="{axis}"/>\n'
        '    <limit lower="-1000" upper="1000" effort="1000" velocity="100"/>\n'
        "  </joint>\n"
    )


def _fixed(name: str, parent: str, child: str, z: float) -> str:
    return (
        f'  <joint name="{name}" type="fixed">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="0 0 {z:.17g}" rpy="0 0 0"/>\n'
        "  </joint>\n"
    )


def compass_urdf(params: CompassParameters | None = None, *, floating_base: bool = False) -> str:
    """URDF text of the compass biped for ``params`` (default: the paper's)."""
    p = params or CompassParameters()
    m, mh, length = p.mass_leg, p.mass_hip, p.leg_length
    parts = ['<?xml version="1.0"?>\n<robot name="compass_gait">\n']
    if floating_base:
        parts.append('  <link name="ground"/>\n  <link name="foot_x"/>\n')
        parts.append(_prismatic("stance_foot_x", "ground", "foot_x", "1 0 0"))
        parts.append(_prismatic("stance_foot_z", "foot_x", "stance_foot", "0 0 1"))
    parts.append('  <link name="stance_foot"/>\n')
    parts.append(f'  <link name="stance_leg">\n{_inertial(m, length / 2)}  </link>\n')
    parts.append(f'  <link name="hip_mass">\n{_inertial(mh, 0.0)}  </link>\n')
    parts.append(f'  <link name="swing_leg">\n{_inertial(m, -length / 2)}  </link>\n')
    parts.append('  <link name="swing_foot"/>\n')
    parts.append(_revolute("stance_ankle", "stance_foot", "stance_leg", 0.0))
    parts.append(_fixed("hip_mass_joint", "stance_leg", "hip_mass", length))
    parts.append(_revolute("hip", "stance_leg", "swing_leg", length))
    parts.append(_fixed("swing_foot_joint", "swing_leg", "swing_foot", -length))
    parts.append("</robot>\n")
    return "".join(parts)


def write_default_urdf(path: Path = DEFAULT_URDF_PATH) -> Path:
    """Regenerate the checked-in default URDF (atomically)."""
    from .io import atomic_write_text

    atomic_write_text(path, compass_urdf())
    return path
